"""The robots: their contexts and decisions, the push to their workers, their saved tasks.

One module per job:

* ``hub`` -- :class:`~.hub.Hub`, which takes every change (planner, worker, swap) and
  coordinates the others;
* ``robots`` -- each robot's record, its read-only view (``RobotState``) and the register;
* ``push`` -- the snapshot and strategy in force: decide, and push only what changed;
* ``messages`` -- decision messages, with the activate/deactivate rule of §3.3;
* ``fanout`` -- worker sessions with their bounded outbox, event subscriptions (a robot's or
  the fleet's, bounded in number), counters;
* ``robot_store`` -- the robots' tasks on disk.
"""
