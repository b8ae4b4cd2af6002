"""The UCI Robot Execution Failures windows (../shared/data) written as a CSV recording.

Each instance of ``lp1.data`` / ``lp4.data`` (a label line, then 15 lines of ``Fx Fy Fz Tx Ty
Tz``; ``../shared/data/README.md``) becomes one window of the CSV layout: ``window`` the
instance's number, ``label`` its class, ``t`` restarting at 0 every window with the documented
rate (15 samples over 315 ms: one every 21 ms), the six integers as ``fx .. tz``. Written in
the test's tmp folder, never into the repository.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

import pytest

#: 15 samples "at regular intervals over 315 ms".
PERIOD_S = 0.021
SAMPLES = 15


def uci_file(name: str) -> Path:
    """``lp1.data`` or ``lp4.data`` of the shared data (``$SLIPKB_DATA`` or ``../shared/data``,
    as ``conftest.shared_data_dir``); skips when absent."""
    data = Path(os.environ.get("SLIPKB_DATA", Path(__file__).resolve().parents[1].parent
                               / "shared" / "data"))
    path = data / "uci_robot_execution_failures" / name
    if not path.is_file():
        pytest.skip(f"real data not found at {path} (set SLIPKB_DATA to ../shared/data)")
    return path


def uci_to_csv(source: Path, out: Path) -> dict[str, str]:
    """Write ``source`` as a windowed CSV recording; returns window -> label."""
    windows: list[tuple[str, list[list[int]]]] = []
    for line in source.read_text(encoding="ascii").splitlines():
        if not line.strip():
            continue
        if line[0] in " \t":
            windows[-1][1].append([int(v) for v in line.split()])
        else:
            windows.append((line.strip(), []))
    labels = {}
    with out.open("w", encoding="utf-8", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["window", "label", "t", "fx", "fy", "fz", "tx", "ty", "tz"])
        for i, (label, rows) in enumerate(windows):
            assert len(rows) == SAMPLES, (source, i)
            name = f"{source.stem}_{i:03d}"
            labels[name] = label
            for k, row in enumerate(rows):
                writer.writerow([name, label, f"{k * PERIOD_S:.3f}", *row])
    return labels
