%*
Integrity checks of the knowledge base's structure: port types, graph shapes, rankings. Each
finding is a problem(Check, Subject, Detail) atom rather than a hard constraint, so every
problem is reported at once. None of them depends on a strategy or a scenario, so slipkb runs
this file once, over the facts alone; what each strategy promises (one selection per scenario,
and coverage) is coverage.lp's, run with the strategy. slipkb turns the atoms into located
messages (slipkb.service.engine.explain).
*%
#include "admissible.lp".
#show problem/3.

% A type that only a port names is still a type, for the port checks below (the strategies need
% only the types detectors produce and controllers consume, so they do not read ports).
type(T) :- port(_,_,_,T).

% --- port types of every connection, and the ports a connection names
problem(port_type, D, connection(X1,P1,A,X2,P2,B)) :-
    connection(D,X1,P1,X2,P2), port(X1,P1,out,A), port(X2,P2,in,B), not feeds(A,B).
has_out(X,P) :- port(X,P,out,_).
has_in(X,P) :- port(X,P,in,_).
problem(unknown_port, D, port(X,P,out)) :- connection(D,X,P,_,_), not has_out(X,P).
problem(unknown_port, D, port(X,P,in)) :- connection(D,_,_,X,P), not has_in(X,P).
problem(unknown_port, D, port(X,P,out)) :- output(D,X,P), not has_out(X,P).
problem(output_type, D, output(X,P,A,T)) :- output(D,X,P), port(X,P,out,A), produces(D,T),
                                            A != T.
problem(not_in_graph, D, node(X)) :- connection(D,X,_,_,_), not graph_node(D,X).
problem(not_in_graph, D, node(X)) :- connection(D,_,_,X,_), not graph_node(D,X).
problem(unknown_type, X, port(P,T)) :- port(X,P,_,T), not data_type(T).
problem(unknown_type, D, output(T)) :- produces(D,T), not data_type(T).
problem(unknown_type, C, input(T)) :- consumes(C,T), not data_type(T).

% --- detector -> controller: every output feeds some controller and every controller is fed
consumed(A) :- produces(_,A), consumes(_,B), feeds(A,B).
fed(B) :- consumes(_,B), produces(_,A), feeds(A,B).
problem(unconsumable, D, type(A)) :- produces(D,A), detector(D), not consumed(A).
problem(unfed, C, type(B)) :- consumes(C,B), controller(C), not fed(B).

% --- graphs are acyclic with sensors as roots
reach(D,X,Y) :- connection(D,X,_,Y,_).
reach(D,X,Z) :- reach(D,X,Y), connection(D,Y,_,Z,_).
problem(cycle, D, node(X)) :- reach(D,X,X).
has_input(D,X) :- connection(D,_,_,X,_).
is_sensor(X) :- sensor(X).
is_sensor(X) :- component(X,sensor).
problem(sensor_not_root, D, node(X)) :- has_input(D,X), is_sensor(X).
problem(root_not_sensor, D, node(X)) :- graph_node(D,X), not has_input(D,X), not is_sensor(X).
problem(unknown_sensor, D, sensor(S)) :- needs_sensor(D,S), not is_sensor(S).

% --- rankings name known detectors, controllers and contexts; no duplicate ranks
problem(unknown_detector, D, ranking(M,R)) :- detector_rank(D,M,R), not detector(D).
problem(unknown_context, D, motion(M)) :- detector_rank(D,M,_), not motion(M).
problem(unknown_controller, C, ranking(T,R)) :- controller_rank(C,T,R), not controller(C).
problem(unknown_context, C, task(T)) :- controller_rank(C,T,_), not task(T).
problem(duplicate_rank, M, ranks(D1,D2,R)) :- detector_rank(D1,M,R), detector_rank(D2,M,R),
                                              D1 < D2.
problem(duplicate_rank, T, ranks(C1,C2,R)) :- controller_rank(C1,T,R), controller_rank(C2,T,R),
                                              C1 < C2.
problem(multiple_ranks, D, context(M,R1,R2)) :- detector_rank(D,M,R1), detector_rank(D,M,R2),
                                                R1 < R2.
problem(multiple_ranks, C, context(T,R1,R2)) :- controller_rank(C,T,R1), controller_rank(C,T,R2),
                                                R1 < R2.
problem(bad_rank, D, context(M,R)) :- detector_rank(D,M,R), R < 1.
problem(bad_rank, C, context(T,R)) :- controller_rank(C,T,R), R < 1.

% --- the strategy's output: at most one selection everywhere; with every sensor present,
