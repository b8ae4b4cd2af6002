%*
What every strategy shares: type compatibility, which detectors are admissible in a scenario
(ranked for its motion, sensors available, output consumable by a controller ranked for its
task), why the others are not, and the controller for a selected detector.
Strategies include this file and define select_detector/2 and their own rejected/3 reasons.
*%
#include "interface.lp".

% --- type compatibility: A feeds B when A = B or A specialises B transitively
type(T) :- data_type(T).
type(T) :- specialises(T,_).
type(T) :- specialises(_,T).
type(T) :- produces(_,T).
type(T) :- consumes(_,T).
feeds(T,T) :- type(T).
feeds(A,C) :- specialises(A,B), feeds(B,C).

% --- per task: which detectors' outputs some controller ranked for the task can consume.
% Kept independent of the scenario so it is grounded once per task, not once per scenario.
task_controller(T,C,R) :- controller_rank(C,T,R), controller(C), task(T).
task_consumable(T,D) :- produces(D,A), task_controller(T,C,_), consumes(C,B), feeds(A,B).

% --- per scenario
missing(Id,D,S) :- scenario(Id), needs_sensor(D,S), not available(Id,S).
lacks(Id,D) :- missing(Id,D,_).
motion_rank(Id,D,R) :- scenario_motion(Id,M), detector_rank(D,M,R), detector(D).
consumable(Id,D) :- scenario_task(Id,T), task_consumable(T,D).
admissible(Id,D,R) :- motion_rank(Id,D,R), not lacks(Id,D), consumable(Id,D).

ranked_for(D,M) :- detector_rank(D,M,_).
excluded(Id,D,missing_sensor(S)) :- missing(Id,D,S).
excluded(Id,D,not_ranked(M)) :- scenario_motion(Id,M), detector(D), not ranked_for(D,M).
excluded(Id,D,not_consumable(A)) :- scenario(Id), produces(D,A), not consumable(Id,D).

% --- the controller for the selected detector: best-ranked for the task that consumes its
% output; ties go to the first name.
scenario_controller(Id,C,R) :- scenario_task(Id,T), task_controller(T,C,R).
ctl_fit(Id,C,R) :- select_detector(Id,D), produces(D,A), scenario_controller(Id,C,R),
                   consumes(C,B), feeds(A,B).
best_ctl_rank(Id,R) :- ctl_fit(Id,_,_), R = #min{ R1 : ctl_fit(Id,_,R1) }.
ctl_tie(Id,C) :- ctl_fit(Id,C,R), best_ctl_rank(Id,R).
ctl_before(Id,C) :- ctl_tie(Id,C), ctl_tie(Id,C2), C2 < C.
select_controller(Id,C) :- ctl_tie(Id,C), not ctl_before(Id,C).

has_detector(Id) :- select_detector(Id,_).
controller_ranked_for(C,T) :- controller_rank(C,T,_).
score(Id,C,R) :- scenario_controller(Id,C,R).
rejected(Id,C,not_ranked(T)) :- scenario_task(Id,T), controller(C), not controller_ranked_for(C,T).
rejected(Id,C,cannot_consume(D,A)) :- select_detector(Id,D), produces(D,A),
                                      scenario_controller(Id,C,_), not ctl_fit(Id,C,_).
rejected(Id,C,worse(W,RW)) :- select_controller(Id,W), ctl_fit(Id,C,_), C != W, ctl_fit(Id,W,RW).
rejected(Id,C,no_detector_for(B)) :- scenario_controller(Id,C,_), not has_detector(Id),
                                     consumes(C,B).
