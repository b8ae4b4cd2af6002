"""The robots: their contexts and decisions, the push to their workers, their saved tasks.

One module per job:

* ``hub`` -- :class:`~.hub.Hub`, which takes every change (planner, worker, swap) and
  coordinates the others;
* ``robots`` -- each robot's record, its read-only view (``RobotState``) and the register;
* ``push`` -- the snapshot and strategy in force: decide, and push only what changed;
* ``messages`` -- decision messages, with the activate/deactivate rule of §3.3;
* ``fanout`` -- worker sessions with their bounded outbox, event subscriptions (a robot's or
  the fleet's, bounded in number), counters;
* ``robot_store`` -- the interface of the robot stores (registrations and tasks kept between
  runs), the one in memory, and the JSON task file of earlier versions;
* ``sqlite_store`` -- the robot store in SQLite (``--state FILE``);
* ``journal`` -- the changes on their way to the store, in order, off the event loop.
"""
