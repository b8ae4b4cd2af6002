"""The contexts' link to run time: what can report a motion, serve a task, run on the robot.

Every strategy reads the same facts through ``rules/admissible.lp``: a detector is admissible
in a scenario only when it is ranked for the motion context, its sensors are on the robot, and
a controller ranked for the task consumes its output. So some mistakes leave whole rows of the
decision table empty whatever the strategy, and each is stated once here, at the line of the
thing that is wrong, instead of once per strategy and (motion, task) pair:

* a ranked motion context the motion monitor can never report (no prototype in the conceptual
  space) and that is not marked ``slip:commanded`` (given from outside: the planner or a
  command), so its rankings are dead;
* a task context no controller is ranked for, a motion context no detector is ranked for;
* a robot on whose sensors no detector can run, and a sensor that ranked detectors need but
  no robot has (one message per sensor, at the robot, where ``slip:hasSensor`` goes).

:func:`explained` says which contexts' coverage holes these findings, or the structural ones of
``consistency.lp`` (an unknown ranked name, ``unfed``, ``unconsumable``), already account for,
so :func:`slipkb.service.engine.checks.root_causes` does not report them again.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, replace

from slipkb.ontology.errors import Problem
from slipkb.ontology.model import KnowledgeBase

#: Finds the file and line of a name (the loader's ``locate``).
Locator = Callable[[str], "tuple[str, int] | None"]


@dataclass(frozen=True)
class Explained:
    """Contexts whose every coverage hole has a cause already reported elsewhere."""

    motions: frozenset[str]
    tasks: frozenset[str]


def link_problems(kb: KnowledgeBase, locate: Locator | None = None) -> tuple[Problem, ...]:
    """Every finding of the module docstring, located at its own subject's line."""
    problems = [
        *_unreportable_motions(kb),
        *_unranked_contexts(kb),
        *_sensor_problems(kb),
    ]
    return tuple(_at(p, locate) for p in problems)


def explained(kb: KnowledgeBase) -> Explained:
    """The motions and tasks whose coverage holes need no message of their own.

    A motion is explained when nothing is ranked for it, or when every detector ranked for it
    is unknown, cannot run on the robot's sensors, or produces what no controller consumes
    (each reported at the detector); a task likewise, by its ranked controllers being unknown
    or fed by no detector the robot can run.
    """
    detectors = {d.name: d for d in kb.detectors}
    controllers = {c.name: c for c in kb.controllers}
    dead = _reported_dead(kb)
    feeds = _feeds(kb)
    consumed_by_any = {
        d.name for d in kb.detectors
        if any((d.output_type, c.input_type) in feeds for c in kb.controllers)
    }

    def good_detector(name: str) -> bool:
        return name in detectors and name not in dead and name in consumed_by_any

    def good_controller(name: str) -> bool:
        c = controllers.get(name)
        return c is not None and any(
            d not in dead and (detectors[d].output_type, c.input_type) in feeds
            for d in detectors
        )

    motions = {
        m.name for m in kb.motion_contexts
        if not any(good_detector(r.subject) for r in kb.detector_rankings if r.context == m.name)
    }
    tasks = {
        t.name for t in kb.task_contexts
        if not any(good_controller(r.subject)
                   for r in kb.controller_rankings if r.context == t.name)
    }
    return Explained(frozenset(motions), frozenset(tasks))


def _unreportable_motions(kb: KnowledgeBase) -> list[Problem]:
    ranked = {r.context for r in kb.detector_rankings}
    space = kb.conceptual_space
    grounded = {p.concept for p in space.prototypes} if space is not None else set()
    dead = [
        m.name for m in kb.motion_contexts
        if m.name in ranked and m.name not in grounded and not m.commanded
    ]
    mark = "mark it slip:commanded true when the planner or a command sets it"
    if space is None and len(dead) > 1:
        # One cause, one message (at the first context): the space itself is missing.
        return [Problem(
            "unreportable",
            f"motion contexts {', '.join(dead)} are ranked but the motion monitor can never "
            f"report them: the knowledge base has no conceptual space (slip:ConceptualSpace "
            f"with a slip:Prototype of each; slipkb prototypes learn writes one), or "
            f"{mark.replace('it ', 'each ', 1)}",
            subject=dead[0],
        )]
    where = (
        f"no prototype in conceptual space {space.name}" if space is not None
        else "the knowledge base has no conceptual space (slip:ConceptualSpace)"
    )
    return [
        Problem(
            "unreportable",
            f"motion context {name} is ranked but the motion monitor can never report it: "
            f"{where}; add a prototype of it (slipkb prototypes learn, or a slip:Prototype "
            f"with slip:prototypeOf {name}) or {mark}",
            subject=name,
        )
        for name in dead
    ]


def _unranked_contexts(kb: KnowledgeBase) -> list[Problem]:
    ranked_motions = {r.context for r in kb.detector_rankings}
    ranked_tasks = {r.context for r in kb.controller_rankings}
    problems = [
        Problem(
            "coverage",
            f"no controller is ranked for task {t.name}, so no strategy can select a detector "
            f"and controller for it in any motion context; rank a controller for it (a "
            f"slip:ContextRanking with slip:forContext {t.name})",
            subject=t.name,
        )
        for t in kb.task_contexts
        if t.name not in ranked_tasks
    ]
    problems.extend(
        Problem(
            "coverage",
            f"no detector is ranked for motion context {m.name}, so no strategy can select a "
            f"detector for it in any task context; rank a detector for it (a "
            f"slip:ContextRanking with slip:forContext {m.name})",
            subject=m.name,
        )
        for m in kb.motion_contexts
        if m.name not in ranked_motions
    )
    return problems


def _sensor_problems(kb: KnowledgeBase) -> list[Problem]:
    """A robot that can run no detector at all (one message, not one per detector); else each
    sensor that ranked detectors need and no robot has."""
    if not kb.robots or not kb.detectors:
        return []
    runnable = _runnable(kb)
    if not runnable:
        needs = "; ".join(
            f"{d.name} needs {', '.join(sorted(d.sensors))}" for d in kb.detectors
        )
        return [
            Problem(
                "sensors",
                f"no detector can run on the sensors of robot {robot.name} "
                f"({', '.join(sorted(robot.sensors)) or 'none'}): {needs}; add the sensors "
                f"to the robot (slip:hasSensor) or a detector built on the ones it has",
                subject=robot.name,
            )
            for robot in kb.robots
        ]
    owned = {s for robot in kb.robots for s in robot.sensors}
    ranked = {r.subject for r in kb.detector_rankings}
    needing: dict[str, list[str]] = defaultdict(list)
    for d in kb.detectors:
        if d.name in ranked:
            for sensor in sorted(d.sensors - owned):
                needing[sensor].append(d.name)
    # One message per missing sensor, where the fix goes: the robot's slip:hasSensor (with
    # several robots, at the sensor's own line).
    robot = kb.robots[0] if len(kb.robots) == 1 else None
    problems = []
    for sensor, users in sorted(needing.items()):
        has = (
            f"robot {robot.name} has no sensor {sensor} (slip:hasSensor)" if robot is not None
            else f"no robot has sensor {sensor} (slip:hasSensor)"
        )
        problems.append(Problem(
            "sensors",
            f"{has}, which ranked detector{'s' if len(users) > 1 else ''} {', '.join(users)} "
            f"need{'' if len(users) > 1 else 's'}, so no strategy can ever select "
            f"{'them' if len(users) > 1 else 'it'}; add the sensor to the robot or remove "
            f"the detector's rankings",
            subject=robot.name if robot is not None else sensor,
        ))
    return problems


def _reported_dead(kb: KnowledgeBase) -> set[str]:
    """The detectors :func:`_sensor_problems` reports as unable to run: every one when none
    can, else the ranked ones that cannot."""
    runnable = _runnable(kb)
    if not runnable:
        return {d.name for d in kb.detectors}
    ranked = {r.subject for r in kb.detector_rankings}
    return {d.name for d in kb.detectors if d.name not in runnable and d.name in ranked}


def _runnable(kb: KnowledgeBase) -> set[str]:
    """The detectors whose sensors are all on some robot (every one, with no robot)."""
    if not kb.robots:
        return {d.name for d in kb.detectors}
    owned = {s for robot in kb.robots for s in robot.sensors}
    return {d.name for d in kb.detectors if d.sensors <= owned}


def _feeds(kb: KnowledgeBase) -> set[tuple[str, str]]:
    """(A, B) for data types A that may feed an in port of type B (A is B or specialises it),
    as ``admissible.lp`` defines it."""
    parents = {t.name: t.parents for t in kb.data_types}
    types = set(parents) | {d.output_type for d in kb.detectors} | {
        c.input_type for c in kb.controllers
    }
    pairs: set[tuple[str, str]] = set()
    for start in types:
        seen = {start}
        todo = [start]
        while todo:
            t = todo.pop()
            for p in parents.get(t, ()):
                if p not in seen:
                    seen.add(p)
                    todo.append(p)
        pairs.update((start, t) for t in seen)
    return pairs


def _at(problem: Problem, locate: Locator | None) -> Problem:
    if locate is None or problem.subject is None:
        return problem
    where = locate(problem.subject)
    return problem if where is None else replace(problem, file=where[0], line=where[1])
