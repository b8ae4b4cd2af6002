"""Decision test cases as data (``rules/cases.toml``), run by ``slipkb test`` and pytest.

Each ``[[case]]`` table names its outcome and states a context and the expected answer::

    [[case]]
    name = "move_base_hand_over_picks_combined"
    strategy = "ranked"              # optional, default: strategies.toml's; "fixed:NAME" allowed
    motion = "move_base"
    task = "hand_over"
    sensors = ["wrench_sensor"]      # optional, default: all of the robot's detector sensors
    detector = "combined_slip_detector"   # "none" when nothing may be selected
    controller = "hand_over_controller"   # "none" likewise
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from slipkb.ontology.errors import KnowledgeBaseError, Problem, SlipkbError
from slipkb.ontology.model import Decision
from slipkb.service.engine.snapshot import Snapshot
from slipkb.service.engine.strategies import STRATEGIES_FILE, read_strategies
from slipkb.service.kb.files import DEFAULT_LIMITS, FileLimits, read_kb_text

CASES_FILE = "cases.toml"
NONE = "none"
_REQUIRED = ("name", "motion", "task", "detector", "controller")
_OPTIONAL = ("strategy", "sensors")


@dataclass(frozen=True)
class DecisionCase:
    """One expected decision (``detector``/``controller`` None: nothing may be selected)."""

    name: str
    strategy: str
    motion: str
    task: str
    sensors: tuple[str, ...] | None
    detector: str | None
    controller: str | None
    file: str = ""
    line: int | None = None


@dataclass(frozen=True)
class CaseResult:
    case: DecisionCase
    passed: bool
    message: str
    decision: Decision | None = None


def load_cases(
    path: Path, limits: FileLimits = DEFAULT_LIMITS, default_strategy: str | None = None
) -> list[DecisionCase]:
    """Read and check a cases file (a regular file of the rules folder, at most
    ``limits.max_file_bytes``: :mod:`slipkb.service.kb.files`).

    A case that names no strategy is for ``default_strategy``; None: the default that
    ``strategies.toml`` beside the file declares.

    Raises:
        KnowledgeBaseError: the file is not TOML, or a case lacks a key, has an unknown key or
            a value of the wrong type (file, line and case name in each Problem).
    """
    try:
        text = read_kb_text(path, path.parent, limits)
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        line = getattr(exc, "lineno", None)
        raise KnowledgeBaseError(
            [Problem("cases", f"not valid TOML: {exc}", file=str(path), line=line)]
        ) from exc
    if default_strategy is None:
        default_strategy = _default_strategy(path, limits)
    raw = data.get("case", [])
    problems: list[Problem] = []
    extra = sorted(set(data) - {"case"})
    if extra:
        problems.append(Problem("cases", f"unknown top-level keys {extra}; use [[case]] tables",
                                file=str(path)))
    if not isinstance(raw, list):
        # `[case]` (one table) or `case = ...` would otherwise run no case and pass.
        problems.append(Problem("cases", "'case' must be an array of tables: write each case "
                                "as a [[case]] table", file=str(path), line=_line_of_key(text)))
    cases: list[DecisionCase] = []
    seen: set[str] = set()
    for index, item in enumerate(raw if isinstance(raw, list) else []):
        label = item.get("name", f"#{index + 1}") if isinstance(item, dict) else f"#{index + 1}"
        line = _line_of(text, str(label))

        def bad(message: str, label: str = str(label), line: int | None = line) -> None:
            problems.append(Problem("cases", f"case {label}: {message}", file=str(path), line=line))

        if not isinstance(item, dict):
            bad("is not a table")
            continue
        missing = [k for k in _REQUIRED if k not in item]
        unknown = sorted(set(item) - set(_REQUIRED) - set(_OPTIONAL))
        if missing:
            bad(f"missing {', '.join(missing)}")
        if unknown:
            bad(f"unknown keys {', '.join(unknown)}; valid: {', '.join(_REQUIRED + _OPTIONAL)}")
        strings = [
            k for k in (*_REQUIRED, "strategy") if k in item and not isinstance(item[k], str)
        ]
        if strings:
            bad(f"{', '.join(strings)} must be strings")
        sensors = item.get("sensors")
        if sensors is not None and not (
            isinstance(sensors, list) and all(isinstance(s, str) for s in sensors)
        ):
            bad("sensors must be a list of sensor names")
        if missing or unknown or strings or (sensors is not None and not isinstance(sensors, list)):
            continue
        if item["name"] in seen:
            bad("duplicate name")
        seen.add(item["name"])
        cases.append(
            DecisionCase(
                name=item["name"],
                strategy=item.get("strategy", default_strategy),
                motion=item["motion"],
                task=item["task"],
                sensors=None if sensors is None else tuple(sensors),
                detector=None if item["detector"] == NONE else item["detector"],
                controller=None if item["controller"] == NONE else item["controller"],
                file=str(path),
                line=line,
            )
        )
    if problems:
        raise KnowledgeBaseError(problems)
    return cases


def _default_strategy(path: Path, limits: FileLimits) -> str:
    if not (path.parent / STRATEGIES_FILE).exists():
        return "ranked"  # a cases file on its own (the strategies are checked with the rules)
    return read_strategies(path.parent, limits).default


def _line_of_key(text: str) -> int | None:
    match = re.search(r"^\s*(\[\s*case\s*\]|case\s*=)", text, re.MULTILINE)
    return None if match is None else text.count("\n", 0, match.start()) + 1


def _line_of(text: str, name: str) -> int | None:
    match = re.search(rf'^\s*name\s*=\s*"{re.escape(name)}"', text, re.MULTILINE)
    return None if match is None else text.count("\n", 0, match.start()) + 1


def run_case(snapshot: Snapshot, case: DecisionCase) -> CaseResult:
    """Decide the case's context and compare with the expected answer."""
    try:
        decision = snapshot.decide(case.motion, case.task, case.sensors, case.strategy)
    except SlipkbError as exc:
        return CaseResult(case, False, str(exc))
    got = (decision.detector, decision.controller)
    want = (case.detector, case.controller)
    if got == want:
        return CaseResult(case, True, decision.explanation.summary, decision)
    message = (
        f"expected {want[0] or NONE} + {want[1] or NONE}, got {got[0] or NONE} + "
        f"{got[1] or NONE}: {decision.explanation.summary}"
    )
    return CaseResult(case, False, message, decision)


def run_cases(snapshot: Snapshot, cases: Iterable[DecisionCase]) -> list[CaseResult]:
    return [run_case(snapshot, case) for case in cases]
