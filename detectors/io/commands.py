"""Motion commands in ROS bags: what the robot's controllers were told, as real ROS messages.

A recording's commands (:attr:`~slipkb.detectors.algorithms.streams.Recording.commands`,
:class:`~slipkb.detectors.algorithms.arbiter.MotionCommand`) are written to and read from the
topics of the Care-O-bot 3's controllers:

============================  ===================================  ================  ==========
topic                         type                                 source            motion
============================  ===================================  ================  ==========
``/base_controller/command``  ``geometry_msgs/Twist``              base_controller   move_base
``/sdh_controller/command``   ``trajectory_msgs/JointTrajectory``  sdh_controller    grasp,
                                                                                     release
``/arm_controller/command``   ``trajectory_msgs/JointTrajectory``  arm_controller    move_arm
============================  ===================================  ================  ==========

Rules (so nothing is silent):

* A velocity command has no duration: a non-zero ``Twist`` commands ``move_base`` for
  :data:`VELOCITY_TIMEOUT` s from its log time (a base controller stops a base whose commands
  stop coming), and a controller repeats it at its rate. Non-zero twists less than the timeout
  apart are one command (what the arbiter makes of them: a repeated command extends itself),
  which a zero twist ends at once. The writer sends a command at :data:`VELOCITY_RATE` Hz,
  then a zero twist at its end, so a command's start and end survive the round trip.
* A trajectory goal lasts until its last point's ``time_from_start`` (> 0 s). Its time is the
  header stamp, or the log time when the stamp is zero (ROS: "start now"). Its joints must be
  the controller's (:data:`HAND_JOINTS`, :data:`ARM_JOINTS`). A hand goal closes the hand
  (``grasp``) when its last point's mean finger flexion is above its first point's, or, with
  one point, above :data:`HAND_CLOSING` rad; else it opens it (``release``).
* A message that is not finite, an empty trajectory (no joints or no points), unknown joints
  or a duration not in (0, 3600] s raise :class:`~slipkb.ontology.errors.RecordingError` naming
  the file, topic and message index.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from rosbags.typesys.store import Typestore
from slipkb.detectors.algorithms.arbiter import MotionCommand
from slipkb.detectors.algorithms.params import ARM_JOINTS, HAND_JOINTS
from slipkb.ontology.errors import RecordingError

BASE_COMMAND_TOPIC = "/base_controller/command"
HAND_COMMAND_TOPIC = "/sdh_controller/command"
ARM_COMMAND_TOPIC = "/arm_controller/command"
TWIST_TYPE = "geometry_msgs/msg/Twist"
TRAJECTORY_TYPE = "trajectory_msgs/msg/JointTrajectory"
TRAJECTORY_POINT_TYPE = "trajectory_msgs/msg/JointTrajectoryPoint"

#: Topic -> (message type, the controller that commands, the motions it commands).
COMMAND_TOPICS: dict[str, tuple[str, str, tuple[str, ...]]] = {
    BASE_COMMAND_TOPIC: (TWIST_TYPE, "base_controller", ("move_base",)),
    HAND_COMMAND_TOPIC: (TRAJECTORY_TYPE, "sdh_controller", ("grasp", "release")),
    ARM_COMMAND_TOPIC: (TRAJECTORY_TYPE, "arm_controller", ("move_arm",)),
}
#: Motion context -> its command topic.
TOPIC_OF_MOTION = {m: topic for topic, (_, _, motions) in COMMAND_TOPICS.items() for m in motions}

#: Seconds a velocity command holds unless repeated.
VELOCITY_TIMEOUT = 0.5
#: Hz at which the writer repeats a velocity command (well inside the timeout).
VELOCITY_RATE = 10.0
#: The forward speed the writer commands (m/s; the simulated base drives at about this).
BASE_SPEED = 0.2
#: The SDH-2's joints that flex the fingers (all but the knuckle; 0 rad: open).
FLEXION_JOINTS = HAND_JOINTS[1:]
#: Mean finger flexion (rad) above which a one-point hand goal closes the hand.
HAND_CLOSING = 0.2
#: The flexion the writer's grasp goal closes to (rad).
HAND_CLOSED = 0.5
#: The longest command accepted (s), as the worker protocol's.
MAX_COMMAND_SECONDS = 3600.0

_JOINTS_OF_TOPIC = {HAND_COMMAND_TOPIC: HAND_JOINTS, ARM_COMMAND_TOPIC: ARM_JOINTS}


# --- writing ------------------------------------------------------------------------------------


def command_messages(
    commands: Sequence[MotionCommand],
    store: Typestore,
    header: Callable[[int, int], Any],
    start_ns: int,
    file: str,
) -> list[tuple[int, str, str, int, Callable[[], Any]]]:
    """The messages of ``commands``: ``(t_ns, topic, msgtype, index, make)`` each.

    Args:
        commands: the recording's commands (times in s from ``start_ns``).
        store: the bag format's typestore.
        header: ``(t_ns, seq) -> std_msgs/Header`` of the bag's format.
        start_ns: the recording's t = 0.
        file: the bag, for errors.

    Raises:
        RecordingError: a command with no topic (its motion), or not finite times.
    """
    types = store.types
    out: list[tuple[int, str, str, int, Callable[[], Any]]] = []
    counts = dict.fromkeys(COMMAND_TOPICS, 0)

    def add(t_ns: int, topic: str, make: Callable[[], Any]) -> None:
        out.append((t_ns, topic, COMMAND_TOPICS[topic][0], counts[topic], make))
        counts[topic] += 1

    vector = types["geometry_msgs/msg/Vector3"]

    def twist(speed: float) -> Callable[[], Any]:
        return lambda: types[TWIST_TYPE](
            linear=vector(x=speed, y=0.0, z=0.0), angular=vector(x=0.0, y=0.0, z=0.0)
        )

    def trajectory(t_ns: int, seq: int, joints: tuple[str, ...], target: list[float],
                   duration: float) -> Callable[[], Any]:
        whole = round(duration * 1e9)
        return lambda: types[TRAJECTORY_TYPE](
            header=header(t_ns, seq),
            joint_names=list(joints),
            points=[
                types[TRAJECTORY_POINT_TYPE](
                    positions=np.asarray(target, dtype=np.float64),
                    velocities=np.zeros(0, dtype=np.float64),
                    accelerations=np.zeros(0, dtype=np.float64),
                    effort=np.zeros(0, dtype=np.float64),
                    time_from_start=types["builtin_interfaces/msg/Duration"](
                        sec=whole // 1_000_000_000, nanosec=whole % 1_000_000_000
                    ),
                )
            ],
        )

    for index, cmd in enumerate(sorted(commands, key=lambda c: c.t)):
        topic = TOPIC_OF_MOTION.get(cmd.motion)
        if topic is None:
            raise RecordingError(
                f"command {index} ({cmd.motion} from {cmd.source}) has no command topic; "
                f"commands of {', '.join(sorted(TOPIC_OF_MOTION))} can be written",
                file=file,
            )
        if not (math.isfinite(cmd.t) and math.isfinite(cmd.duration) and cmd.duration > 0):
            raise RecordingError(
                f"command {index} ({cmd.motion}) at t={cmd.t} for {cmd.duration} s: times must "
                "be finite and the duration > 0",
                file=file,
                topic=topic,
            )
        t_ns = start_ns + round(cmd.t * 1e9)
        end_ns = start_ns + round((cmd.t + cmd.duration) * 1e9)
        if topic == BASE_COMMAND_TOPIC:
            period_ns = round(1e9 / VELOCITY_RATE)
            for at in range(t_ns, end_ns, period_ns):
                add(at, topic, twist(BASE_SPEED))
            add(end_ns, topic, twist(0.0))
            continue
        if topic == HAND_COMMAND_TOPIC:
            flex = HAND_CLOSED if cmd.motion == "grasp" else 0.0
            target = [0.0 if j == "sdh_knuckle_joint" else flex for j in HAND_JOINTS]
        else:
            target = [0.0] * len(ARM_JOINTS)
        add(t_ns, topic, trajectory(t_ns, counts[topic], _JOINTS_OF_TOPIC[topic], target,
                                    cmd.duration))
    return out


# --- reading ------------------------------------------------------------------------------------


class CommandReader:
    """Turns one command topic's messages back into :class:`MotionCommand` s (module rules)."""

    def __init__(self, file: str, topic: str) -> None:
        self.file, self.topic = file, topic
        _, self.source, _ = COMMAND_TOPICS[topic]
        self.found: list[tuple[int, str, float]] = []  # (t_ns, motion, duration s)
        self._run: list[int] | None = None  # [start, last] of the velocity command running

    def _error(self, index: int, text: str) -> RecordingError:
        return RecordingError(text, file=self.file, topic=self.topic, index=index)

    def add(self, index: int, msg: Any, log_ns: int) -> None:
        if self.topic == BASE_COMMAND_TOPIC:
            self._twist(index, msg, int(log_ns))
        else:
            self._trajectory(index, msg, int(log_ns))

    def _twist(self, index: int, msg: Any, log_ns: int) -> None:
        values = [msg.linear.x, msg.linear.y, msg.linear.z,
                  msg.angular.x, msg.angular.y, msg.angular.z]
        if not all(math.isfinite(v) for v in values):
            raise self._error(index, f"velocity command {values} is not finite")
        moving = any(v != 0.0 for v in values)
        timeout_ns = round(VELOCITY_TIMEOUT * 1e9)
        run = self._run
        if run is not None and (not moving or log_ns - run[1] > timeout_ns):
            # A stop ends it now; a gap longer than the timeout ended it at the timeout.
            end = log_ns if not moving and log_ns - run[1] <= timeout_ns else run[1] + timeout_ns
            self._close(end)
            run = None
        if moving:
            if run is None:
                self._run = [log_ns, log_ns]
            else:
                run[1] = log_ns

    def _close(self, end_ns: int) -> None:
        assert self._run is not None
        start = self._run[0]
        if end_ns > start:
            self.found.append((start, "move_base", (end_ns - start) / 1e9))
        self._run = None

    def _trajectory(self, index: int, msg: Any, log_ns: int) -> None:
        names = [str(n) for n in msg.joint_names]
        points = list(msg.points)
        if not names or not points:
            raise self._error(
                index, f"empty trajectory ({len(names)} joints, {len(points)} points); a goal "
                "names the controller's joints and has at least one point"
            )
        valid = _JOINTS_OF_TOPIC[self.topic]
        unknown = [n for n in names if n not in valid]
        if unknown or len(set(names)) != len(names):
            raise self._error(
                index, f"joints {unknown or names} are not the {self.source}'s (each once); "
                f"valid: {', '.join(valid)}"
            )
        flexion = [names.index(j) for j in FLEXION_JOINTS if j in names]
        means = []
        for k, point in enumerate(points):
            positions = np.asarray(point.positions, dtype=np.float64)
            if positions.size != len(names) or not np.isfinite(positions).all():
                raise self._error(
                    index, f"point {k} has positions {positions.tolist()}; "
                    f"{len(names)} finite values expected (one per joint)"
                )
            means.append(float(positions[flexion].mean()) if flexion else 0.0)
        last = points[-1].time_from_start
        duration = int(last.sec) + int(last.nanosec) / 1e9
        if not (0.0 < duration <= MAX_COMMAND_SECONDS):
            raise self._error(
                index, f"the last point's time_from_start is {duration:g} s; a goal lasts "
                f"(0, {MAX_COMMAND_SECONDS:g}] s"
            )
        stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        t_ns = stamp or log_ns
        if self.topic == ARM_COMMAND_TOPIC:
            motion = "move_arm"
        else:
            if not flexion:
                raise self._error(
                    index, f"a hand goal moves no finger joint; give one of "
                    f"{', '.join(FLEXION_JOINTS)}"
                )
            closing = means[-1] > means[0] if len(means) > 1 else means[-1] > HAND_CLOSING
            motion = "grasp" if closing else "release"
        self.found.append((t_ns, motion, duration))

    def finish(self, start_ns: int) -> list[MotionCommand]:
        if self._run is not None:
            self._close(self._run[1] + round(VELOCITY_TIMEOUT * 1e9))
        return [
            MotionCommand((t_ns - start_ns) / 1e9, motion, duration, self.source)
            for t_ns, motion, duration in self.found
        ]

    def first_ns(self) -> int | None:
        starts = [t for t, _, _ in self.found] + ([self._run[0]] if self._run else [])
        return min(starts) if starts else None
