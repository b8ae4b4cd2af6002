%*
ranked: the paper's rule-based selection (section 3.3). In each scenario the admissible
detector with the best (lowest) rank for the motion context wins; ties go to the first name.
The controller is the best-ranked one for the task that consumes the detector's output
(admissible.lp).
*%
#include "admissible.lp".

best_rank(Id,R) :- admissible(Id,_,_), R = #min{ R1 : admissible(Id,_,R1) }.
tie(Id,D) :- admissible(Id,D,R), best_rank(Id,R).
tie_before(Id,D) :- tie(Id,D), tie(Id,D2), D2 < D.
select_detector(Id,D) :- tie(Id,D), not tie_before(Id,D).

score(Id,D,R) :- motion_rank(Id,D,R).
rejected(Id,D,Why) :- excluded(Id,D,Why).
rejected(Id,D,worse(W,RW)) :- admissible(Id,D,_), select_detector(Id,W), D != W,
                              admissible(Id,W,RW).
