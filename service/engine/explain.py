"""Words for what the ASP programs say: ``rejected/3`` reasons, summaries, ``problem/3`` atoms.

The strategies and consistency checks yield terms such as ``missing_sensor(wrench_sensor)`` or
``port_type(D, connection(...))``; this module is the one place that turns them into sentences
for people (the CLI, the HTTP API and ``slipkb validate`` all show these).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from functools import lru_cache
from typing import Union

from slipkb.ontology.errors import Problem
from slipkb.service.engine.strategies import Wording

#: A ground ASP term as plain Python: a number, a constant, or ``(name, (args...))``.
Term = Union[int, str, tuple[str, tuple["Term", ...]]]  # noqa: UP007 - recursive alias

_TOKENS = re.compile(r'"(?:\\.|[^"\\])*"|-?\d+|[A-Za-z_\'][A-Za-z0-9_\']*|[(),]')


def parse_term(text: str) -> Term:
    """Parse clingo's text of a ground term, e.g. ``rejected(3,d,worse(e,1))``.

    clingo's Python Symbol API costs microseconds per attribute; one ``str(symbol)`` and this
    parser are several times faster on large answer sets.
    """
    tokens = _TOKENS.findall(text)
    term, end = _parse(tokens, 0)
    if end != len(tokens):
        raise ValueError(f"trailing text in ASP term {text!r}")
    return term


def _parse(tokens: list[str], i: int) -> tuple[Term, int]:
    token = tokens[i]
    if token[0] == "-" or token[0].isdigit():
        return int(token), i + 1
    if i + 1 < len(tokens) and tokens[i + 1] == "(":
        args: list[Term] = []
        i += 2
        while tokens[i] != ")":
            arg, i = _parse(tokens, i)
            args.append(arg)
            if tokens[i] == ",":
                i += 1
        return (token, tuple(args)), i + 1
    return token, i + 1


def _name(term: Term) -> str:
    return term[0] if isinstance(term, tuple) else str(term)


def _args(term: Term) -> list[str]:
    return [_show(a) for a in term[1]] if isinstance(term, tuple) else []


def _show(term: Term) -> str:
    if isinstance(term, tuple):
        return f"{term[0]}({','.join(_show(a) for a in term[1])})"
    return str(term)


@lru_cache(maxsize=65536)
def reason_text(
    reason: str,
    *,
    kind: str,
    score: int | None,
    score_label: str,
    task: str,
    wording: Wording,
    motion: str = "",
    consumes: str | None = None,
) -> str:
    """One ``rejected(Id, Name, Reason)`` reason in the strategy's words (cached: reasons
    repeat a lot; a strategy's :class:`Wording` is hashed by identity).

    Args:
        reason: The Reason term as clingo prints it, e.g. ``missing_sensor(wrench_sensor)``.
        kind: ``detector`` or ``controller``.
        score: The loser's own score, if it has one.
        score_label: What detector scores mean for the strategy ("rank", "expected cost");
            controllers' scores are their ranks for the task.
        task: The scenario's task context.
        wording: The strategy's wording (``strategies.toml``).
        motion: The scenario's motion context.
        consumes: For a controller, the data type its input port takes.
    """
    term = parse_term(reason)
    name, args = _name(term), _args(term)
    label = score_label if kind == "detector" else "rank"
    template = wording.reasons.get(name)
    if name == "worse" and len(args) == 2 and score is not None and str(score) == args[1]:
        template = wording.reasons.get("tie", template)
    if template is None:
        return f"excluded by {_show(term)}"
    fields = {
        "own": f"{label} {score}" if score is not None else "unscored",
        "label": label,
        "context_kind": "motion" if kind == "detector" else "task",
        "task": task,
        "motion": motion,
        "consumes": consumes or "another type",
    }
    try:
        return template.format(*args, **fields)
    except (IndexError, KeyError):  # a template with more arguments than this reason has
        return f"excluded by {_show(term)}"


def summary_text(
    *,
    wording: Wording,
    score_label: str,
    motion: str,
    task: str,
    sensors: Iterable[str],
    detector: str | None,
    detector_score: int | None,
    detector_output: str | None,
    controller: str | None,
    controller_rank: int | None,
    loser_reasons: Sequence[tuple[str, str]],
) -> str:
    """One line: why the winner won, in the strategy's words, or why nothing fits."""
    if detector is None:
        available = ", ".join(sorted(sensors)) or "no sensors"
        why = "; ".join(f"{name}: {reason}" for name, reason in loser_reasons[:4])
        return f"no detector fits {motion}/{task} with {available}: {why}" if why else (
            f"no detector fits {motion}/{task} with {available}"
        )
    fields = {
        "motion": motion, "task": task, "sensors": ", ".join(sorted(sensors)) or "no sensors",
        "detector": detector, "score": detector_score, "score_label": score_label,
        "output": detector_output, "controller": controller or "no controller",
        "controller_score": controller_rank,
    }
    tail = wording.then if controller is not None else wording.no_controller
    return "; ".join(t.format(**fields) for t in (wording.winner, tail) if t)


def problem_from_atom(
    atom: Term, *, strategy: str, valid: dict[str, list[str]]
) -> tuple[Problem, tuple[str, ...]]:
    """A ``problem(Check, Subject, Detail)`` atom as a Problem (not yet located in a file).

    Returns:
        The Problem and the names of the individuals to locate it at, best first (e.g. the
        ranking of ``ranking:<detector>:<context>``, then the detector).

    Args:
        atom: The atom.
        strategy: The strategy the check ran with (named in strategy-dependent messages).
        valid: Valid names by kind (``motion``, ``task``, ``detector``, ``controller``), so
            messages about unknown names can list the valid ones.
    """
    if not isinstance(atom, tuple) or len(atom[1]) != 3:
        return Problem("consistency", f"malformed problem atom {_show(atom)}"), ()
    check_term, subject_term, detail = atom[1]
    check, subject = _name(check_term), _show(subject_term)
    args = _args(detail)
    detail_name = _name(detail)
    pair = _args(subject_term)

    def listed(kind: str) -> str:
        return ", ".join(sorted(valid.get(kind, []))) or "(none)"

    message: str
    problem_subject = subject
    hints: tuple[str, ...] = (subject,)
    if check == "port_type":
        x1, p1, a, x2, p2, b = args
        message = (
            f"{subject}: connection {x1}.{p1} ({a}) -> {x2}.{p2} ({b}): an out port of type {a} "
            f"cannot feed an in port of type {b} ({a} is not {b} and does not specialise it)"
        )
    elif check == "unknown_port":
        x, p, direction = args
        message = f"{subject} uses {direction} port {p} of {x}, which {x} does not declare"
    elif check == "output_type":
        x, p, a, t = args
        message = f"{subject}'s output port {x}.{p} carries {a}, but {subject} declares output {t}"
    elif check == "not_in_graph":
        message = f"{subject} connects {args[0]}, which is not one of its graph's components"
    elif check == "unknown_type":
        message = f"{subject}: {_show(detail)} names a data type that is not declared"
    elif check == "unconsumable":
        message = f"no controller can consume {subject}'s output {args[0]}"
    elif check == "unfed":
        message = f"no detector produces {args[0]} (or a type that specialises it) for {subject}"
    elif check == "cycle":
        message = (f"{subject}'s perception graph has a cycle through {args[0]}; "
                   "graphs must be acyclic")
    elif check == "sensor_not_root":
        message = f"{subject}: sensor {args[0]} has an incoming connection; sensors must be roots"
    elif check == "root_not_sensor":
        message = f"{subject}: {args[0]} has no input but is not a sensor; roots must be sensors"
    elif check == "unknown_sensor":
        message = f"{subject} needs {args[0]}, which is not a sensor of the knowledge base"
    elif check == "unknown_detector":
        message = (f"a ranking for {args[0]} names {subject}, which is not a detector "
                   f"(valid: {listed('detector')})")
        hints = (f"ranking:{subject}:{args[0]}", args[0])
    elif check == "unknown_controller":
        message = (f"a ranking for {args[0]} names {subject}, which is not a controller "
                   f"(valid: {listed('controller')})")
        hints = (f"ranking:{subject}:{args[0]}", args[0])
    elif check == "unknown_context":
        kind = detail_name  # motion or task
        message = (f"{subject} is ranked for {args[0]}, which is not a {kind} context "
                   f"(valid: {listed(kind)})")
        hints = (f"ranking:{subject}:{args[0]}", subject)
    elif check == "duplicate_rank":
        first, second, rank = args
        message = f"{first} and {second} both have rank {rank} for {subject}; ranks must differ"
        problem_subject = second
        hints = (f"ranking:{second}:{subject}", second, subject)
    elif check == "multiple_ranks":
        context, r1, r2 = args
        message = f"{subject} has two ranks ({r1} and {r2}) for {context}"
        hints = (f"ranking:{subject}:{context}", subject)
    elif check == "bad_rank":
        context, rank = args
        message = f"{subject} has rank {rank} for {context}; ranks start at 1 (best)"
        hints = (f"ranking:{subject}:{context}", subject)
    elif check == "ambiguous":
        motion, task = pair[0], pair[1]
        message = (f"strategy {strategy} selects {args[0]} {detail_name} for {motion}/{task}; "
                   "exactly one is allowed")
        problem_subject = motion
        hints = (motion, task)
    elif check == "coverage":
        motion, task = pair[0], pair[1]
        what = "detector" if detail_name == "no_detector" else "controller"
        message = (f"strategy {strategy} has no admissible {what} for motion {motion} and task "
                   f"{task} with all sensors present")
        problem_subject = motion
        hints = (motion, task)
    else:
        message = f"{subject}: {_show(detail)}"
    return Problem(check, message, subject=problem_subject), hints
