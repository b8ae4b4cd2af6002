%*
What every strategy promises, checked on its own output: exactly one detector and one
controller per scenario, and, for a complete strategy (require_coverage), a selection for every
(motion, task) pair with all sensors present. slipkb runs this file together with a strategy,
over the whole decision table of a small knowledge base or, for a large one, over the scenarios
with all sensors (slipkb.service.engine.checks), and reports the findings as problem/3 atoms
like consistency.lp's.
*%
#include "interface.lp".
#show problem/3.

% exactly one detector and one controller for each (motion, task) pair
detectors_chosen(Id,N) :- scenario(Id), N = #count{ D : select_detector(Id,D) }.
controllers_chosen(Id,N) :- scenario(Id), N = #count{ C : select_controller(Id,C) }.
problem(ambiguous, scenario(M,T,Id), detectors(N)) :- detectors_chosen(Id,N), N > 1,
    scenario_motion(Id,M), scenario_task(Id,T).
problem(ambiguous, scenario(M,T,Id), controllers(N)) :- controllers_chosen(Id,N), N > 1,
    scenario_motion(Id,M), scenario_task(Id,T).
problem(coverage, pair(M,T), no_detector) :- require_coverage, all_sensors(Id),
    detectors_chosen(Id,0), scenario_motion(Id,M), scenario_task(Id,T).
problem(coverage, pair(M,T), no_controller) :- require_coverage, all_sensors(Id),
    detectors_chosen(Id,1), controllers_chosen(Id,0), scenario_motion(Id,M), scenario_task(Id,T).
