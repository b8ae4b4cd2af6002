%*
expected_cost: among the admissible detectors (admissible.lp), the one with the lowest
expected cost for the task in the motion context:

    cost(D) = miss_cost(T) * (1000 - tp(D,M)) + false_alarm_cost(T) * fp(D,M)

(rates per mille). A rate that was never measured for the motion context is charged the worst
case (tp 0, fp 1000), so measured detectors are preferred and, among unmeasured ones, the rank
decides. Solved as a clingo optimisation, independently for each scenario slipkb asks about
(or for a whole small table at once: the scenarios do not interact, so the optimum of the sum
is every scenario's own). Ties in cost are broken by rank at the lower priority; ranks are
unique per motion context (consistency.lp reports duplicates), so the optimum is unique.
slipkb runs it with --opt-strategy=usc (see slipkb.service.strategies).

Dominance pruning: a detector whose cost is above the scenario's least cost can never be in
an optimal answer, so only least-cost detectors enter the choice. The #minimize statements
still state the whole objective; the pruning only keeps a table of thousands of scenarios
from becoming a search over hundreds of thousands of choice atoms (measured: 800 scenarios x
200 detectors took over 400 s unpruned, seconds pruned; bench/bench_kb.py).
*%
#include "admissible.lp".

known_fp(Id,D) :- admissible(Id,D,_), scenario_motion(Id,M), detector_fp(D,M,_).
known_tp(Id,D) :- admissible(Id,D,_), scenario_motion(Id,M), detector_tp(D,M,_).
fp(Id,D,P) :- admissible(Id,D,_), scenario_motion(Id,M), detector_fp(D,M,P).
fp(Id,D,1000) :- admissible(Id,D,_), not known_fp(Id,D).
tp(Id,D,P) :- admissible(Id,D,_), scenario_motion(Id,M), detector_tp(D,M,P).
tp(Id,D,0) :- admissible(Id,D,_), not known_tp(Id,D).
cost(Id,D,K) :- admissible(Id,D,_), scenario_task(Id,T), fp(Id,D,FP), tp(Id,D,TP),
                miss_cost(T,KM), false_alarm_cost(T,KF), K = KM*(1000-TP) + KF*FP.
has_admissible(Id) :- admissible(Id,_,_).

least_cost(Id,K) :- has_admissible(Id), K = #min{ K1 : cost(Id,_,K1) }.
least(Id,D) :- cost(Id,D,K), least_cost(Id,K).

{ select_detector(Id,D) : least(Id,D) } = 1 :- has_admissible(Id).
#minimize { K@3,Id,D : select_detector(Id,D), cost(Id,D,K) }.
#minimize { R@2,Id,D : select_detector(Id,D), admissible(Id,D,R) }.

score(Id,D,K) :- cost(Id,D,K).
rejected(Id,D,Why) :- excluded(Id,D,Why).
rejected(Id,D,worse(W,KW)) :- admissible(Id,D,_), select_detector(Id,W), D != W, cost(Id,W,KW).
rejected(Id,D,unmeasured(M)) :- admissible(Id,D,_), scenario_motion(Id,M), select_detector(Id,W),
                                D != W, not known_fp(Id,D).
