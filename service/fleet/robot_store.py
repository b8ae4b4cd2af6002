"""The robots' task contexts on disk, so a restarted service knows what every robot was doing.

Only the planner's part is kept (robot -> task context): motion, sensors and what is active
come back from each worker's ``hello``, so after a restart every robot converges to the right
decision without the planner having to say its tasks again. The file is JSON, replaced
atomically (written beside, then renamed), so a crash never leaves half a file.
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

from slipkb.ontology.errors import KnowledgeBaseError, Problem

log = logging.getLogger(__name__)

FORMAT = "slipkb-robot-tasks/1"


def load_tasks(path: Path) -> dict[str, str]:
    """The tasks saved in ``path`` (empty when the file does not exist yet).

    Raises:
        KnowledgeBaseError: the file exists but is not a task file (says where and why).
    """
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return {}
    except OSError as exc:
        raise KnowledgeBaseError(
            [Problem("state_file", f"cannot read it: {exc}", str(path))]
        ) from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise KnowledgeBaseError(
            [Problem("state_file", f"not JSON: {exc.msg}", str(path), exc.lineno)]
        ) from exc
    tasks = data.get("tasks") if isinstance(data, dict) else None
    if (
        not isinstance(data, dict)
        or data.get("format") != FORMAT
        or not isinstance(tasks, dict)
        or not all(isinstance(k, str) and isinstance(v, str) for k, v in tasks.items())
    ):
        raise KnowledgeBaseError(
            [
                Problem(
                    "state_file",
                    f'expected {{"format": "{FORMAT}", "tasks": {{robot: task}}}}',
                    str(path),
                )
            ]
        )
    return dict(tasks)


def save_tasks(path: Path, tasks: Mapping[str, str]) -> None:
    """Replace ``path`` with ``tasks`` atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    body = json.dumps({"format": FORMAT, "tasks": dict(sorted(tasks.items()))}, indent=2)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as out:
            out.write(body + "\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
