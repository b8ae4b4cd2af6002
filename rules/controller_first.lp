%*
controller_first: the controller comes first. In each scenario the best-ranked controller for
the task that some admissible detector (admissible.lp) can feed wins; the detector is then the
best-ranked admissible detector for the motion whose output that controller consumes. Ties go
to the first name. admissible.lp's controller rule picks the same controller for the selected
detector (a better-ranked one that consumes its output would have been fed by it), so its
controller reasons (worse, cannot_consume) stay true here.
*%
#include "admissible.lp".

fed(Id,C,R) :- scenario_controller(Id,C,R), consumes(C,B), admissible(Id,D,_), produces(D,A),
               feeds(A,B).
first_rank(Id,R) :- fed(Id,_,_), R = #min{ R1 : fed(Id,_,R1) }.
first_tie(Id,C) :- fed(Id,C,R), first_rank(Id,R).
first_before(Id,C) :- first_tie(Id,C), first_tie(Id,C2), C2 < C.
first(Id,C) :- first_tie(Id,C), not first_before(Id,C).

for_first(Id,D,R) :- first(Id,C), consumes(C,B), admissible(Id,D,R), produces(D,A), feeds(A,B).
best_for_first(Id,R) :- for_first(Id,_,_), R = #min{ R1 : for_first(Id,_,R1) }.
det_tie(Id,D) :- for_first(Id,D,R), best_for_first(Id,R).
det_before(Id,D) :- det_tie(Id,D), det_tie(Id,D2), D2 < D.
select_detector(Id,D) :- det_tie(Id,D), not det_before(Id,D).

score(Id,D,R) :- motion_rank(Id,D,R).
rejected(Id,D,Why) :- excluded(Id,D,Why).
rejected(Id,D,not_consumed_by(C,A)) :- admissible(Id,D,_), first(Id,C), produces(D,A),
                                       not for_first(Id,D,_).
rejected(Id,D,worse(W,RW)) :- for_first(Id,D,_), select_detector(Id,W), D != W,
                              admissible(Id,W,RW).
rejected(Id,C,not_fed(B)) :- scenario_controller(Id,C,_), consumes(C,B), has_detector(Id),
                             not fed(Id,C,_).
