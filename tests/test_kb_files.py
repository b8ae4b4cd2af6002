"""Only regular files inside the knowledge base are read, each and their number bounded: a
named pipe, a link out and an oversized file are refused by name, and nothing blocks."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from kb_fixtures import copy_kb
from slipkb.ontology.errors import KnowledgeBaseError
from slipkb.service.engine.validate import check_kb
from slipkb.service.kb.files import FileLimits, list_kb_files, read_kb_file
from slipkb.service.kb.paths import content_hash, kb_paths
from slipkb.service.kb.revisions import kb_files


def problems(kb: Path) -> list[str]:
    return [f"{p.check}: {p.message}" for p in check_kb(kb).problems]


def test_a_named_pipe_is_refused_without_blocking(tmp_path: Path) -> None:
    kb = copy_kb(tmp_path)
    os.mkfifo(kb / "rules" / "fifo.lp")  # no writer: an ordinary open would wait for good
    os.mkfifo(kb / "ontology" / "fifo.ttl")
    found = problems(kb)
    assert "files: fifo.lp is a named pipe (FIFO), not a regular file; only regular files are " \
           "read from a knowledge base" in found
    assert any(p.startswith("files: fifo.ttl is a named pipe") for p in found), found
    content_hash(kb_paths(kb))  # returns
    with pytest.raises(KnowledgeBaseError, match=r"fifo\.lp is a named pipe"):
        kb_files(kb)  # the working tree of a history


def test_a_link_out_of_the_knowledge_base_is_refused_and_one_inside_is_read(
    tmp_path: Path,
) -> None:
    kb = copy_kb(tmp_path)
    outside = tmp_path / "secret.lp"
    outside.write_text("secret.\n")
    (kb / "rules" / "out.lp").symlink_to(outside)
    (kb / "rules" / "zero.lp").symlink_to("/dev/zero")
    (kb / "rules" / "same.lp").symlink_to(kb / "rules" / "fixed.lp")
    found = [p for p in problems(kb) if p.startswith("files")]
    assert len(found) == 2, found
    assert found[0].startswith(f"files: out.lp leads (a symbolic link) to {outside}, outside")
    assert found[1].startswith("files: zero.lp leads (a symbolic link) to /dev/zero, outside")


def test_a_file_over_the_size_limit_is_refused_by_its_size(tmp_path: Path) -> None:
    kb = copy_kb(tmp_path)
    big = kb / "ontology" / "big.ttl"
    with big.open("wb") as out:
        out.truncate(50 * 1024 * 1024)  # 50 MB, sparse: the refusal reads none of it
    with pytest.raises(KnowledgeBaseError) as refused:
        read_kb_file(big, kb)
    assert refused.value.problems[0].message == (
        "big.ttl is 52428800 bytes, larger than the 4194304 bytes a knowledge-base file may "
        "have (setting max_file_bytes)")
    assert any("big.ttl is 52428800 bytes" in p for p in problems(kb))


def test_a_folder_with_too_many_files_is_refused_before_reading(tmp_path: Path) -> None:
    for i in range(4):
        (tmp_path / f"r{i}.lp").write_text("a.\n")
    assert len(list_kb_files(tmp_path, lambda p: True, limits=FileLimits(max_files=4))) == 4
    with pytest.raises(KnowledgeBaseError, match="more than 3 knowledge-base files; at most 3"):
        list_kb_files(tmp_path, lambda p: True, limits=FileLimits(max_files=3))


def test_slipkb_validate_on_a_folder_with_a_fifo_says_so_and_exits_non_zero(
    tmp_path: Path,
) -> None:
    kb = copy_kb(tmp_path)
    os.mkfifo(kb / "rules" / "fifo.lp")
    # A real process: a hang would be this test's timeout, not a pass.
    run = subprocess.run(
        [sys.executable, "-m", "slipkb.clients", "validate", "--no-reasoner", "--kb", str(kb)],
        capture_output=True, text=True, timeout=120,
    )
    assert run.returncode == 1, run.stdout + run.stderr
    assert "fifo.lp is a named pipe (FIFO), not a regular file" in run.stdout + run.stderr
