%*
fixed: the baselines of the paper's evaluation, one configured detector always. It runs
whenever its sensors are available and some controller ranked for the task consumes its
output; the controller is the best-ranked such one (admissible.lp). The strategy spec
fixed:NAME overrides the constant below (clingo -c fixed_detector=NAME).
A baseline does not promise a selection for every context.
*%
#include "admissible.lp".
#const fixed_detector=combined_slip_detector.

configured(Id,D) :- scenario(Id), detector(D), D = fixed_detector.
select_detector(Id,D) :- configured(Id,D), not lacks(Id,D), consumable(Id,D).

score(Id,D,R) :- motion_rank(Id,D,R).
rejected(Id,D,missing_sensor(S)) :- configured(Id,D), missing(Id,D,S).
rejected(Id,D,not_consumable(A)) :- configured(Id,D), produces(D,A), not consumable(Id,D).
rejected(Id,D,not_configured(fixed_detector)) :- scenario(Id), detector(D), D != fixed_detector.
