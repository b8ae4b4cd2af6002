%*
The input and output of every slipkb strategy.

Facts are exported from the ontology by slipkb.service.facts (one fact per line, every name
is the IRI local name of the individual). Strategies (the files rules/strategies.toml declares)
read only these predicates and yield only the output predicates declared at the end
(interface_output/2, with the reasons of rejected/3 as interface_reason/2); rules/strategies.toml
names every strategy.
ASP has no reals: rates are integers per mille.
*%

%*! data_type(T)
A port data type (wrench, pressure_matrix, signed_slip_signal, ...).
*%
#defined data_type/1.
%*! specialises(A,B)
Data type A is a direct sub type of B; an out port of type A may feed an in port of type B
when A = B or A specialises B transitively.
*%
#defined specialises/2.
%*! directional(T)
Values of data type T carry the direction of the slip (slip up / slip down).
*%
#defined directional/1.

%*! sensor(S)
A sensor of the knowledge base (a root of perception graphs).
*%
#defined sensor/1.
%*! robot_sensor(S)
Sensor S is mounted on the robot the decisions are for.
*%
#defined robot_sensor/1.
%*! component(X,Kind)
A perception-graph node; Kind is sensor or processing.
*%
#defined component/2.
%*! port(X,P,Dir,Type)
Component X has port P with direction Dir (in or out) carrying data type Type.
*%
#defined port/4.

%*! detector(D)
A slip detector (a perception graph).
*%
#defined detector/1.
%*! graph_node(D,X)
Component X is a node of detector D's graph.
*%
#defined graph_node/2.
%*! connection(D,X1,P1,X2,P2)
In detector D the out port P1 of X1 feeds the in port P2 of X2.
*%
#defined connection/5.
%*! output(D,X,P)
Detector D's result leaves through out port P of component X.
*%
#defined output/3.
%*! produces(D,Type)
Detector D's output has data type Type.
*%
#defined produces/2.
%*! needs_sensor(D,S)
Detector D needs sensor S (a root of its graph).
*%
#defined needs_sensor/2.

%*! controller(C)
A grasp controller.
*%
#defined controller/1.
%*! consumes(C,Type)
Controller C's input port takes data type Type (or any type that specialises it).
*%
#defined consumes/2.

%*! motion(M)
A motion context (grasp, release, move_base, move_arm, hold).
*%
#defined motion/1.
%*! task(T)
A task context (pick, place, carry, hand_over).
*%
#defined task/1.
%*! miss_cost(T,K)
Integer cost of a missed slip in task T.
*%
#defined miss_cost/2.
%*! false_alarm_cost(T,K)
Integer cost of a false slip alarm in task T.
*%
#defined false_alarm_cost/2.

%*! detector_rank(D,M,R)
Detector D has rank R (1 = best) for motion context M.
*%
#defined detector_rank/3.
%*! detector_fp(D,M,PerMille)
Measured false-positive rate of D in motion context M, per mille of non-slip trials.
*%
#defined detector_fp/3.
%*! detector_tp(D,M,PerMille)
Measured true-positive rate of D in motion context M, per mille of slip trials.
*%
#defined detector_tp/3.
%*! controller_rank(C,T,R)
Controller C has rank R (1 = best) for task context T.
*%
#defined controller_rank/3.

%*! scenario(Id)
A context to decide; Id is an integer. The decision table has one scenario per
(motion, task, set of available detector sensors).
*%
#defined scenario/1.
%*! scenario_motion(Id,M)
Scenario Id is in motion context M.
*%
#defined scenario_motion/2.
%*! scenario_task(Id,T)
Scenario Id is in task context T.
*%
#defined scenario_task/2.
%*! available(Id,S)
Sensor S delivers data in scenario Id.
*%
#defined available/2.
%*! all_sensors(Id)
Every detector sensor of the robot is available in scenario Id.
*%
#defined all_sensors/1.
%*! require_coverage
Set when the strategy promises a selection for every (motion, task) pair with all sensors
present (consistency.lp then reports each pair without one).
*%
#defined require_coverage/0.

%*! select_detector(Id,D)   (output)
The strategy runs detector D in scenario Id (at most one).
*%
%*! select_controller(Id,C)  (output)
The strategy feeds D's output to controller C in scenario Id (at most one).
*%
%*! score(Id,Name,Score)    (output)
The strategy's figure for candidate Name (a detector or controller) in scenario Id: a rank
for ranked, an expected cost for expected_cost.
*%
%*! rejected(Id,Name,Reason) (output)
Why candidate Name lost in scenario Id. Reason is one of the interface_reason/2 terms below:
missing_sensor(S), not_ranked(Ctx), not_consumable(Type), worse(Winner,WinnerScore),
cannot_consume(Detector,Type), no_detector_for(Type), unmeasured(M), not_configured(D),
not_fed(Type), not_consumed_by(Controller,Type).
*%

% The same, checkable: slipkb validate (slipkb.service.engine.interface) refuses a strategy
% that yields an output predicate in another shape or a rejected/3 reason not listed here, and
% wants the wording of every reason it yields in strategies.toml.
interface_output(select_detector,2).
interface_output(select_controller,2).
interface_output(score,3).
interface_output(rejected,3).
interface_reason(missing_sensor,1).
interface_reason(not_ranked,1).
interface_reason(not_consumable,1).
interface_reason(worse,2).
interface_reason(cannot_consume,2).
interface_reason(no_detector_for,1).
interface_reason(unmeasured,1).
interface_reason(not_configured,1).
interface_reason(not_fed,1).
interface_reason(not_consumed_by,2).

#show select_detector/2.
#show select_controller/2.
#show score/3.
#show rejected/3.
