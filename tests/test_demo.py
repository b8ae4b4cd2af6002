"""``slipkb demo`` as a user runs it (a process): exit 0, the figure, a summary that says
handed over; and without the figure (in this process)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from cli_runner import slipkb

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


def test_demo_without_figure_writes_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)  # where the figure would go by default (slipkb-out/)
    result = slipkb(capsys, "demo", "--no-figure")
    assert result.returncode == 0, result.stdout + result.stderr
    assert not (tmp_path / "slipkb-out").exists()
