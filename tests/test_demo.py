"""``slipkb demo`` as a user runs it: exit 0, the figure, a summary that says handed over."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e


def test_demo_hands_the_object_over_and_writes_the_figure(tmp_path: Path) -> None:
    out = tmp_path / "out"
    result = subprocess.run(
        [sys.executable, "-m", "slipkb.clients", "demo", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        check=False,
    )
    text = result.stdout
    assert result.returncode == 0, text + result.stderr
    assert "SIMULATED" in text
    assert "HANDED OVER" in text and "dropped: no" in text
    assert "demo: OK" in text
    # The story happened in order: pick, carry (a slip and a tightening), hand over (release).
    order = [
        "task -> pick",
        "task -> carry",
        "tighten_on_slip_controller: tighten",
        "task -> hand_over",
        "hand_over_controller: release",
        "handed over",
    ]
    positions = [text.find(marker) for marker in order]
    assert -1 not in positions, [m for m, p in zip(order, positions, strict=True) if p < 0]
    assert positions == sorted(positions)
    png = out / "demo_timeline.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 20_000


def test_demo_without_figure_writes_nothing(tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "slipkb.clients", "demo", "--no-figure"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert not (tmp_path / "slipkb-out").exists()
