"""The one way a knowledge-base file is read: regular files only, inside the folder, bounded.

A knowledge base is a folder a stranger may have written into (an edit over HTTP, a hand
edit under ``--watch``, a copied folder given to ``slipkb validate``), so reading it must not
block, follow a link out, or take any amount of memory:

* a named pipe, a device or a socket is refused without waiting on it: the file is opened
  with ``O_NONBLOCK`` (an ``open`` of a FIFO with no writer would otherwise wait for good)
  and ``fstat`` of the open descriptor must say ``S_ISREG``, so a file swapped after a check
  is still caught;
* a symbolic link is followed only when it resolves to a file inside the knowledge-base
  folder, and the resolved file is opened with ``O_NOFOLLOW`` (a link swapped in between is
  refused, not followed);
* a file larger than :attr:`FileLimits.max_file_bytes` is refused by its size before it is
  read (and a file that grows while read is cut off one byte past the limit, then refused);
  a folder with more than :attr:`FileLimits.max_files` files is refused before any is read.

Each refusal is a :class:`~slipkb.ontology.errors.Problem` of check ``files`` that names the
file and says what is allowed.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from slipkb.ontology.errors import KnowledgeBaseError, Problem

#: Default largest knowledge-base file (the same as the largest upload, ``max_file_bytes``).
DEFAULT_MAX_FILE_BYTES = 4 * 1024 * 1024
#: Default most files in one of the knowledge base's folders (``ontology/`` or ``rules/``).
DEFAULT_MAX_FILES = 512

_OPEN_FLAGS = os.O_RDONLY | os.O_NONBLOCK | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)


@dataclass(frozen=True)
class FileLimits:
    """How much of a knowledge base is read (settings ``max_file_bytes`` and ``max_kb_files``).

    Attributes:
        max_file_bytes: Largest file read, in bytes.
        max_files: Most files of one kind (``*.ttl`` of ``ontology/``, ``*.lp`` of ``rules/``).
    """

    max_file_bytes: int = DEFAULT_MAX_FILE_BYTES
    max_files: int = DEFAULT_MAX_FILES


DEFAULT_LIMITS = FileLimits()


class RefusedFile(KnowledgeBaseError):
    """A knowledge-base file that is not read (its one Problem says why and what is allowed)."""


def read_kb_file(path: Path, root: Path, limits: FileLimits = DEFAULT_LIMITS) -> bytes:
    """The bytes of one knowledge-base file, read under the rules of the module docstring.

    Args:
        path: The file (under ``root``).
        root: The knowledge-base folder a link may not leave (the folder holding
            ``ontology/`` and ``rules/``, or one of those).
        limits: The largest file read.

    Raises:
        RefusedFile: not a regular file, a link out of ``root``, too large, or unreadable.
    """
    path = Path(path)
    try:
        # Resolved first, so a link (of the file or of a folder on the way) that leaves the
        # knowledge base is refused; the resolved name is then opened without following links.
        target = path.resolve(strict=True)
        real_root = Path(root).resolve()
        if not target.is_relative_to(real_root):
            raise _refused(
                path, f"leads (a symbolic link) to {target}, outside the knowledge-base folder "
                f"{real_root}; only regular files inside it (or links to them) are read",
            )
        fd = os.open(target, _OPEN_FLAGS)
    except RefusedFile:
        raise
    except OSError as exc:
        raise _refused(path, f"cannot be opened: {exc.strerror or exc}; "
                       "only regular files inside the knowledge-base folder are read") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise _refused(path, f"is {_kind(info.st_mode)}, not a regular file; only regular "
                           "files are read from a knowledge base")
        if info.st_size > limits.max_file_bytes:
            raise _too_large(path, info.st_size, limits)
        chunks: list[bytes] = []
        size = 0
        while size <= limits.max_file_bytes:
            chunk = os.read(fd, min(1 << 20, limits.max_file_bytes + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
        if size > limits.max_file_bytes:
            raise _too_large(path, size, limits)  # it grew while read
        return b"".join(chunks)
    except OSError as exc:
        raise _refused(path, f"cannot be read: {exc.strerror or exc}") from None
    finally:
        os.close(fd)


def read_kb_text(path: Path, root: Path, limits: FileLimits = DEFAULT_LIMITS) -> str:
    """:func:`read_kb_file` decoded as UTF-8.

    Raises:
        RefusedFile: as :func:`read_kb_file`, or the bytes are not UTF-8.
    """
    raw = read_kb_file(path, root, limits)
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise RefusedFile([Problem(
            "files", f"not UTF-8 text (byte {exc.start}): knowledge-base files must be UTF-8",
            file=str(path), line=line,
        )]) from None


def list_kb_files(
    folder: Path,
    select: Callable[[Path], bool],
    *,
    recursive: bool = False,
    limits: FileLimits = DEFAULT_LIMITS,
) -> list[Path]:
    """The entries of ``folder`` (sorted) that ``select`` takes, at most ``limits.max_files``.

    Only names are looked at (``lstat``, never ``open``), so listing never blocks; what is not
    a regular file is refused when read (:func:`read_kb_file`), with its name. Sub-folders
    are walked when ``recursive``, without following links to folders.

    Raises:
        RefusedFile: more than ``limits.max_files`` entries are selected.
    """
    found: list[Path] = []
    stack = [Path(folder)]
    while stack:
        current = stack.pop()
        try:
            entries = sorted(os.scandir(current), key=lambda e: e.name)
        except OSError:
            continue  # a missing folder is the caller's to report
        for entry in entries:
            path = Path(entry.path)
            if recursive and entry.is_dir(follow_symlinks=False):
                stack.append(path)
            elif not entry.is_dir(follow_symlinks=False) and select(path):
                found.append(path)
                if len(found) > limits.max_files:
                    raise RefusedFile([Problem(
                        "files", f"{folder} holds more than {limits.max_files} knowledge-base "
                        f"files; at most {limits.max_files} are read (setting max_kb_files)",
                        file=str(folder),
                    )])
    return sorted(found)


def _kind(mode: int) -> str:
    if stat.S_ISFIFO(mode):
        return "a named pipe (FIFO)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISDIR(mode):
        return "a folder"
    return "not a regular file"


def _too_large(path: Path, size: int, limits: FileLimits) -> RefusedFile:
    return _refused(path, f"is {size} bytes, larger than the {limits.max_file_bytes} bytes a "
                    "knowledge-base file may have (setting max_file_bytes)")


def _refused(path: Path, why: str) -> RefusedFile:
    return RefusedFile([Problem("files", f"{path.name} {why}", file=str(path))])
