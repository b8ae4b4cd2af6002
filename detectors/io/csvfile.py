"""CSV recordings in and out: one row per moment, one column per reading.

The layout (``docs/recordings.md``, section "CSV recordings"):

======================================  ======================================================
column                                  holds
======================================  ======================================================
``t``                                   time in seconds (required, in every row)
``fx fy fz tx ty tz``                   a wrench sample (N, Nm): all six or none of the columns
``tactile.<pad>.<row>.<col>``           one tactile cell (raw reading); each pad a full grid
``<joint>``                             a joint position (any other column name)
``<joint>.velocity``                    a joint velocity
``label``                               the ground-truth action from this row on (optional)
``window``                              rows with the same value form one recording (optional)
``tactile.seq``, ``wrench.seq``         header sequence numbers (optional; written by
                                        ``slipkb convert`` so dropped frames survive)
======================================  ======================================================

Rules this module applies (so nothing is silent):

* A row's empty cells mean "no sample of that stream at this time": a stream's sample is in a
  row when any of its cells is filled, and then all of them must be (a wrench with five of its
  six numbers is an error naming the empty one). A joint column left empty while others of the
  same row are filled is an error as well.
* Rows with the same ``window`` value are one recording (contiguous rows; a window that
  reappears after another is an error), so time restarts and the force detector tares per
  window. Without the column the whole file is one window.
* Within a window ``t`` does not go back. Times are shifted so that the earliest sample of
  the streams read is 0, as for bags (``Recording.start_ns`` keeps the shift).
* ``label``: a row whose label differs from the last one starts a label segment (the bag's
  ``/label`` topic); empty cells continue the current label. A window whose labels are all the
  same has that label as its own (:attr:`Window.label`).
* Joints without ``.velocity`` columns get velocities differentiated from positions (and
  ``meta`` says so); with velocity columns, positions may be absent (NaN).
* Bounded: at most :data:`MAX_ROWS` data rows and :data:`MAX_COLUMNS` columns; every cell a
  finite number (``label`` and ``window`` are text).

Every problem raises :class:`~slipkb.ontology.errors.CsvError` naming the file, the line
(1-based, the header is line 1), the column (1-based, with its name) and what is valid.
"""

from __future__ import annotations

import csv
import math
import os
import re
from collections.abc import Collection, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from slipkb.detectors.algorithms.streams import (
    JointStream,
    Labels,
    Recording,
    TactileStream,
    WrenchStream,
)
from slipkb.ontology.errors import CsvError, LabelError

__all__ = [
    "MAX_COLUMNS",
    "MAX_ROWS",
    "WRENCH_COLUMNS",
    "Window",
    "read_csv_windows",
    "write_csv",
]

#: Data rows a CSV recording may hold (about 2.8 hours at 100 Hz).
MAX_ROWS = 1_000_000
#: Columns a CSV recording may hold (six SDH-2 pads are 486 tactile cells).
MAX_COLUMNS = 10_000
#: The wrench columns, in this order.
WRENCH_COLUMNS = ("fx", "fy", "fz", "tx", "ty", "tz")
_TACTILE = re.compile(r"^tactile\.([^.]+)\.(\d+)\.(\d+)$")
_SPECIAL = ("t", "label", "window", "tactile.seq", "wrench.seq")
_STREAMS = ("tactile", "wrench", "joints", "labels")


@dataclass(frozen=True)
class Window:
    """One recording of a file: a whole bag, or the rows of one ``window`` value of a CSV.

    Attributes:
        name: the ``window`` value (None: the file has no windows).
        label: the label of every labelled row of the window, when they all agree, else None.
        recording: its streams.
        line: the line of its first row (CSV), for messages.
    """

    name: str | None
    label: str | None
    recording: Recording
    line: int | None = None


@dataclass
class _Layout:
    """The header, classified."""

    t: int
    wrench: list[int] | None
    pads: dict[str, dict[tuple[int, int], int]]
    pad_shapes: dict[str, tuple[int, int]]
    joints: list[str]
    position: dict[str, int]
    velocity: dict[str, int]
    label: int | None
    window: int | None
    seq: dict[str, int]
    names: list[str]


def _column(names: Sequence[str], index: int) -> str:
    return f"{index + 1} ({names[index]})"


def _layout(file: str, header: list[str]) -> _Layout:
    if len(header) > MAX_COLUMNS:
        raise CsvError(
            f"{len(header)} columns; at most {MAX_COLUMNS} are read", file=file, line=1
        )
    names = [h.strip() for h in header]
    seen: dict[str, int] = {}
    for i, name in enumerate(names):
        if not name:
            raise CsvError(
                "empty column name; every column needs a name (t, fx..tz, "
                "tactile.<pad>.<row>.<col>, a joint name, <joint>.velocity, label, window)",
                file=file,
                line=1,
                column=str(i + 1),
            )
        if name in seen:
            raise CsvError(
                f"column name {name!r} repeated (also column {seen[name] + 1})",
                file=file,
                line=1,
                column=_column(names, i),
            )
        seen[name] = i
    if "t" not in seen:
        raise CsvError(
            f"no column 't' (time in seconds); the header has: {', '.join(names[:12])}"
            f"{', ...' if len(names) > 12 else ''}",
            file=file,
            line=1,
        )
    wrench_found = [c for c in WRENCH_COLUMNS if c in seen]
    if wrench_found and len(wrench_found) != 6:
        missing = [c for c in WRENCH_COLUMNS if c not in seen]
        raise CsvError(
            f"wrench columns {', '.join(wrench_found)} without {', '.join(missing)}; a wrench "
            "needs all six of fx fy fz tx ty tz",
            file=file,
            line=1,
        )
    pads: dict[str, dict[tuple[int, int], int]] = {}
    position: dict[str, int] = {}
    velocity: dict[str, int] = {}
    joints: list[str] = []
    for i, name in enumerate(names):
        if name in _SPECIAL or name in WRENCH_COLUMNS:
            continue
        match = _TACTILE.match(name)
        if match:
            pads.setdefault(match[1], {})[(int(match[2]), int(match[3]))] = i
            continue
        if name.startswith("tactile."):
            raise CsvError(
                f"{name!r} is not a tactile cell; expected tactile.<pad>.<row>.<col> with "
                "row and column numbers from 0 (or tactile.seq)",
                file=file,
                line=1,
                column=_column(names, i),
            )
        joint, dot, rest = name.rpartition(".")
        if dot and rest == "velocity" and joint:
            velocity[joint] = i
        else:
            joint = name
            position[joint] = i
        if joint not in joints:
            joints.append(joint)
    shapes: dict[str, tuple[int, int]] = {}
    for pad, cells in pads.items():
        rows = 1 + max(r for r, _ in cells)
        cols = 1 + max(c for _, c in cells)
        if len(cells) != rows * cols:
            missing_cells = [
                f"tactile.{pad}.{r}.{c}"
                for r in range(rows)
                for c in range(cols)
                if (r, c) not in cells
            ]
            raise CsvError(
                f"pad {pad!r} is not a full grid: {rows} x {cols} cells expected, "
                f"{len(missing_cells)} missing ({', '.join(missing_cells[:4])}"
                f"{', ...' if len(missing_cells) > 4 else ''})",
                file=file,
                line=1,
            )
        shapes[pad] = (rows, cols)
    if velocity and position and set(velocity) != set(joints):
        without = sorted(set(joints) - set(velocity))
        raise CsvError(
            f"joints {', '.join(without[:6])} have no .velocity column while others do; give "
            "a velocity column for every joint or for none (velocities are then "
            "differentiated from positions)",
            file=file,
            line=1,
        )
    if velocity and position and set(position) != set(joints):
        without = sorted(set(joints) - set(position))
        raise CsvError(
            f"joints {', '.join(without[:6])} have a .velocity column but no position "
            "column while others have one; give positions for every joint or for none",
            file=file,
            line=1,
        )
    seq = {s.split(".")[0]: seen[s] for s in ("tactile.seq", "wrench.seq") if s in seen}
    return _Layout(
        t=seen["t"],
        wrench=[seen[c] for c in WRENCH_COLUMNS] if wrench_found else None,
        pads=pads,
        pad_shapes=shapes,
        joints=joints,
        position=position,
        velocity=velocity,
        label=seen.get("label"),
        window=seen.get("window"),
        seq=seq,
        names=names,
    )


@dataclass
class _WindowRows:
    """One window's samples while reading."""

    name: str | None
    line: int
    t_rows: list[float] = field(default_factory=list)
    wrench_t: list[float] = field(default_factory=list)
    wrench: list[list[float]] = field(default_factory=list)
    wrench_seq: list[int] = field(default_factory=list)
    tactile_t: list[float] = field(default_factory=list)
    tactile: list[list[float]] = field(default_factory=list)
    tactile_seq: list[int] = field(default_factory=list)
    joint_t: list[float] = field(default_factory=list)
    position: list[list[float]] = field(default_factory=list)
    velocity: list[list[float]] = field(default_factory=list)
    label_t: list[float] = field(default_factory=list)
    label_names: list[str] = field(default_factory=list)
    label_lines: list[int] = field(default_factory=list)
    last_t: float = -math.inf


class _Reader:
    def __init__(self, file: str, layout: _Layout, wanted: set[str]) -> None:
        self.file = file
        self.layout = layout
        self.wanted = wanted
        self.tactile_columns = [
            layout.pads[pad][(r, c)]
            for pad, (rows, cols) in layout.pad_shapes.items()
            for r in range(rows)
            for c in range(cols)
        ]

    def number(self, cell: str, line: int, index: int, what: str) -> float:
        try:
            value = float(cell)
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise CsvError(
                f"{cell!r} is not a finite number; {what} must be a finite number (an empty "
                "cell means no sample of that stream at this time)",
                file=self.file,
                line=line,
                column=_column(self.layout.names, index),
            )
        return value

    def group(
        self, row: list[str], columns: Sequence[int], line: int, what: str
    ) -> list[float] | None:
        """The numbers of one stream's columns in a row; None when all are empty."""
        cells = [row[i].strip() for i in columns]
        filled = [bool(c) for c in cells]
        if not any(filled):
            return None
        if not all(filled):
            empty = columns[filled.index(False)]
            full = columns[filled.index(True)]
            raise CsvError(
                f"empty while column {_column(self.layout.names, full)} of the same {what} "
                f"sample is filled; a {what} sample fills all its columns or none",
                file=self.file,
                line=line,
                column=_column(self.layout.names, empty),
            )
        return [self.number(c, line, i, what) for c, i in zip(cells, columns, strict=True)]

    def seq(self, row: list[str], stream: str, line: int, default: int) -> int:
        index = self.layout.seq.get(stream)
        if index is None:
            return default
        cell = row[index].strip()
        if not cell:
            raise CsvError(
                f"empty in a row with a {stream} sample; give the sequence number of every "
                f"{stream} sample or drop the column",
                file=self.file,
                line=line,
                column=_column(self.layout.names, index),
            )
        value = self.number(cell, line, index, f"{stream}.seq")
        if value != int(value) or value < 0:
            raise CsvError(
                f"{cell!r}: a sequence number is an integer >= 0",
                file=self.file,
                line=line,
                column=_column(self.layout.names, index),
            )
        return int(value)

    def add(self, win: _WindowRows, row: list[str], line: int) -> None:
        lay = self.layout
        t = self.number(row[lay.t].strip(), line, lay.t, "t (seconds)")
        if t < win.last_t:
            raise CsvError(
                f"t = {t:g} s goes back in time (previous row {win.last_t:g} s); rows of one "
                "window must be in time order",
                file=self.file,
                line=line,
                column=_column(lay.names, lay.t),
            )
        win.last_t = t
        win.t_rows.append(t)
        if lay.wrench is not None and "wrench" in self.wanted:
            values = self.group(row, lay.wrench, line, "wrench")
            if values is not None:
                self.no_repeat(win.wrench_t, t, "wrench", line)
                win.wrench_seq.append(self.seq(row, "wrench", line, len(win.wrench)))
                win.wrench_t.append(t)
                win.wrench.append(values)
        if self.tactile_columns and "tactile" in self.wanted:
            values = self.group(row, self.tactile_columns, line, "tactile")
            if values is not None:
                self.no_repeat(win.tactile_t, t, "tactile", line)
                win.tactile_seq.append(self.seq(row, "tactile", line, len(win.tactile)))
                win.tactile_t.append(t)
                win.tactile.append(values)
        if lay.joints and "joints" in self.wanted:
            pos_cols = [lay.position[j] for j in lay.joints if j in lay.position]
            vel_cols = [lay.velocity[j] for j in lay.joints if j in lay.velocity]
            values = self.group(row, pos_cols + vel_cols, line, "joint")
            if values is not None:
                self.no_repeat(win.joint_t, t, "joint", line)
                n = len(lay.joints)
                win.joint_t.append(t)
                win.position.append(values[:n] if pos_cols else [math.nan] * n)
                win.velocity.append(values[len(pos_cols):] if vel_cols else [])
        if lay.label is not None:
            name = row[lay.label].strip()
            if name and (not win.label_names or win.label_names[-1] != name):
                win.label_t.append(t)
                win.label_names.append(name)
                win.label_lines.append(line)

    def no_repeat(self, times: list[float], t: float, what: str, line: int) -> None:
        if times and times[-1] == t:
            raise CsvError(
                f"a second {what} sample at t = {t:g} s; a stream has one sample per time",
                file=self.file,
                line=line,
                column=_column(self.layout.names, self.layout.t),
            )

    def finish(
        self, win: _WindowRows, require: Collection[str], known: Collection[str] | None
    ) -> Window:
        lay = self.layout
        present = {
            "wrench": bool(win.wrench),
            "tactile": bool(win.tactile),
            "joints": bool(win.joint_t),
            "labels": bool(win.label_names),
        }
        where = f"window {win.name!r}" if win.name is not None else "the file"
        for stream in sorted(require):
            if not present[stream]:
                columns = {
                    "wrench": "fx fy fz tx ty tz",
                    "tactile": "tactile.<pad>.<row>.<col>",
                    "joints": "<joint> or <joint>.velocity",
                    "labels": "label",
                }[stream]
                raise CsvError(
                    f"{where} has no {stream} samples (columns {columns}); the header has: "
                    f"{_header_text(lay.names)}",
                    file=self.file,
                    line=win.line,
                )
        if known is not None:
            for name, line in zip(win.label_names, win.label_lines, strict=True):
                if name not in known:
                    column = _column(lay.names, lay.label or 0)
                    raise LabelError(
                        f"line {line}, column {column}: label {name!r} names no known "
                        f"action; valid: {', '.join(known)}",
                        file=self.file,
                    )
        firsts = [
            times[0]
            for stream, times in (
                ("wrench", win.wrench_t),
                ("tactile", win.tactile_t),
                ("joints", win.joint_t),
                ("labels", win.label_t),
            )
            if times and stream in self.wanted
        ]
        t0 = min(firsts) if firsts else (win.t_rows[0] if win.t_rows else 0.0)

        def rel(times: list[float]) -> np.ndarray:
            return np.asarray(times, dtype=np.float64) - t0

        meta = {"format": "csv"}
        if win.name is not None:
            meta["window"] = win.name
        wrench = tactile = joints = labels = None
        if present["wrench"] and "wrench" in self.wanted:
            data = np.asarray(win.wrench, dtype=np.float64).reshape(-1, 6)
            wrench = WrenchStream(
                t=rel(win.wrench_t),
                seq=np.asarray(win.wrench_seq, dtype=np.int64),
                force=np.ascontiguousarray(data[:, :3]),
                torque=np.ascontiguousarray(data[:, 3:]),
            )
        if present["tactile"] and "tactile" in self.wanted:
            flat = np.asarray(win.tactile, dtype=np.float64)
            pads, start = [], 0
            for rows, cols in lay.pad_shapes.values():
                pads.append(flat[:, start : start + rows * cols].reshape(-1, rows, cols).copy())
                start += rows * cols
            tactile = TactileStream(
                t=rel(win.tactile_t),
                seq=np.asarray(win.tactile_seq, dtype=np.int64),
                pads=tuple(pads),
                pad_names=tuple(lay.pad_shapes),
            )
        if present["joints"] and "joints" in self.wanted:
            t = rel(win.joint_t)
            position = np.asarray(win.position, dtype=np.float64).reshape(len(t), -1)
            if lay.velocity:
                velocity = np.asarray(win.velocity, dtype=np.float64).reshape(len(t), -1)
            else:
                velocity = _differentiate(t, position)
                meta["joints_velocity"] = "differentiated from positions (no .velocity columns)"
            joints = JointStream(t, tuple(lay.joints), position, velocity)
        if present["labels"] and "labels" in self.wanted:
            labels = Labels(t=rel(win.label_t), names=tuple(win.label_names))
        distinct = set(win.label_names)
        return Window(
            name=win.name,
            label=win.label_names[0] if len(distinct) == 1 else None,
            recording=Recording(
                start_ns=round(t0 * 1e9),
                tactile=tactile,
                wrench=wrench,
                joints=joints,
                labels=labels,
                source=self.file if win.name is None else f"{self.file} (window {win.name})",
                meta=meta,
            ),
            line=win.line,
        )


def _header_text(names: Sequence[str]) -> str:
    return ", ".join(names[:10]) + (f", ... ({len(names)} columns)" if len(names) > 10 else "")


def _differentiate(t: np.ndarray, position: np.ndarray) -> np.ndarray:
    if len(t) < 2:
        return np.zeros_like(position)
    return np.asarray(np.gradient(position, t, axis=0), dtype=np.float64)


def _rows(file: str, handle: Iterator[str]) -> Iterator[tuple[int, list[str]]]:
    reader = csv.reader(handle)
    try:
        for row in reader:
            yield reader.line_num, row
    except csv.Error as exc:
        raise CsvError(
            f"not a CSV file ({exc}); expected comma-separated values with a header row",
            file=file,
            line=reader.line_num,
        ) from exc


def read_csv_windows(
    path: str | os.PathLike[str],
    *,
    require: Collection[str] = (),
    streams: Collection[str] | None = None,
    known_actions: Collection[str] | None = None,
) -> tuple[Window, ...]:
    """Read a CSV recording (the layout of the module docstring) into its windows.

    Args:
        path: the CSV file.
        require: streams (``tactile``, ``wrench``, ``joints``, ``labels``) every window must
            have.
        streams: read only these streams (plus ``require``); None reads every stream.
        known_actions: when given, every label must be one of these names (``LabelError``).

    Returns:
        One :class:`Window` per ``window`` value in file order (one when there is no column).

    Raises:
        CsvError: the file cannot be read, or a header, row or cell is invalid (file, line,
            column and what is valid).
    """
    wanted = set(_STREAMS if streams is None else streams) | set(require)
    unknown = wanted - set(_STREAMS)
    if unknown:
        raise ValueError(f"unknown streams: {sorted(unknown)}; valid: {_STREAMS}")
    file = str(path)
    p = Path(path)
    if not p.is_file():
        raise CsvError("no such file" if not p.exists() else "not a file", file=file)
    try:
        handle = p.open(encoding="utf-8", newline="")
    except OSError as exc:
        raise CsvError(f"cannot open: {exc.strerror}", file=file) from exc
    with handle:
        try:
            return _read(file, handle, wanted, require, known_actions)
        except UnicodeDecodeError as exc:
            raise CsvError(
                f"not UTF-8 text ({exc.reason} at byte {exc.start}); a CSV recording is text",
                file=file,
            ) from exc


def _read(
    file: str,
    handle: Iterator[str],
    wanted: set[str],
    require: Collection[str],
    known: Collection[str] | None,
) -> tuple[Window, ...]:
    rows = _rows(file, handle)
    header = next(rows, None)
    if header is None:
        raise CsvError("the file is empty; a CSV recording starts with a header row", file=file)
    layout = _layout(file, header[1])
    reader = _Reader(file, layout, wanted)
    windows: list[_WindowRows] = []
    done: dict[str, int] = {}
    current: _WindowRows | None = None
    count = 0
    for line, row in rows:
        if not row or all(not c.strip() for c in row):
            continue  # blank lines separate nothing and carry nothing
        count += 1
        if count > MAX_ROWS:
            raise CsvError(f"more than {MAX_ROWS} data rows; split the file", file=file, line=line)
        if len(row) != len(layout.names):
            raise CsvError(
                f"{len(row)} cells, the header has {len(layout.names)} columns; a row has one "
                "cell per column (empty cells for streams without a sample)",
                file=file,
                line=line,
            )
        name = row[layout.window].strip() if layout.window is not None else None
        if layout.window is not None and not name:
            raise CsvError(
                "empty window; every row of a file with a window column names its window",
                file=file,
                line=line,
                column=_column(layout.names, layout.window),
            )
        if current is None or name != current.name:
            if name is not None and name in done:
                raise CsvError(
                    f"window {name!r} appears again after other rows (it started on line "
                    f"{done[name]}); a window's rows must be contiguous",
                    file=file,
                    line=line,
                    column=_column(layout.names, layout.window or 0),
                )
            current = _WindowRows(name, line)
            windows.append(current)
            if name is not None:
                done[name] = line
        reader.add(current, row, line)
    if not windows:
        raise CsvError("no data rows after the header", file=file, line=2)
    return tuple(reader.finish(w, require, known) for w in windows)


# --- writing ------------------------------------------------------------------------------------


def _cell(value: float) -> str:
    if math.isnan(value):
        return ""
    text = repr(float(value))
    return text[:-2] if text.endswith(".0") else text


def write_csv(recording: Recording, path: str | os.PathLike[str]) -> int:
    """Write a recording in the CSV layout: one row per sample of each stream, in time order.

    Times are the recording's (seconds from its start); sequence numbers go to ``tactile.seq``
    and ``wrench.seq`` so dropped frames stay visible; numbers are written so that reading
    them back gives the same floats; joint positions are left out when any is missing (NaN).
    Rows at equal times keep the order wrench, tactile, joints, label.

    Returns:
        The number of data rows written.
    """
    header = ["t"]
    w, tac, j, lab = recording.wrench, recording.tactile, recording.joints, recording.labels
    if w is not None:
        header += [*WRENCH_COLUMNS, "wrench.seq"]
    if tac is not None:
        for name, pad in zip(tac.pad_names, tac.pads, strict=True):
            header += [
                f"tactile.{name}.{r}.{c}" for r in range(pad.shape[1]) for c in range(pad.shape[2])
            ]
        header.append("tactile.seq")
    # Positions missing anywhere (NaN: a bag whose joint states carry velocities only) are
    # left out as columns: the layout has no partial joint samples.
    positions = j is not None and not np.isnan(j.position).any()
    if j is not None:
        header += [*(j.names if positions else ()), *(f"{n}.velocity" for n in j.names)]
    if lab is not None:
        header.append("label")
    index = {name: i for i, name in enumerate(header)}
    rows: list[tuple[float, int, list[str]]] = []

    def row_at(t: float) -> list[str]:
        row = [""] * len(header)
        row[0] = _cell(t)
        return row

    if w is not None:
        for k in range(len(w)):
            row = row_at(float(w.t[k]))
            for c, v in zip(WRENCH_COLUMNS, (*w.force[k], *w.torque[k]), strict=True):
                row[index[c]] = _cell(float(v))
            row[index["wrench.seq"]] = str(int(w.seq[k]))
            rows.append((float(w.t[k]), 0, row))
    if tac is not None:
        first = index[f"tactile.{tac.pad_names[0]}.0.0"]
        for k in range(len(tac)):
            row = row_at(float(tac.t[k]))
            cells = np.concatenate([p[k].ravel() for p in tac.pads])
            row[first : first + cells.size] = [_cell(float(v)) for v in cells]
            row[index["tactile.seq"]] = str(int(tac.seq[k]))
            rows.append((float(tac.t[k]), 1, row))
    if j is not None:
        first = index[j.names[0] if positions else f"{j.names[0]}.velocity"]
        for k in range(len(j)):
            row = row_at(float(j.t[k]))
            values = (*j.position[k], *j.velocity[k]) if positions else tuple(j.velocity[k])
            row[first : first + len(values)] = [_cell(float(v)) for v in values]
            rows.append((float(j.t[k]), 2, row))
    if lab is not None:
        for k, name in enumerate(lab.names):
            row = row_at(float(lab.t[k]))
            row[index["label"]] = name
            rows.append((float(lab.t[k]), 3, row))
    rows.sort(key=lambda r: (r[0], r[1]))
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    with target.open("w", encoding="utf-8", newline="") as handle:
        out = csv.writer(handle, lineterminator="\n")
        out.writerow(header)
        out.writerows(r[2] for r in rows)
    return len(rows)
