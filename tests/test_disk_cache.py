"""The disk cache of checked knowledge bases: used when nothing changed, never trusted blindly."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from kb_fixtures import copy_kb, edit
from slipkb.service.engine import disk_cache
from slipkb.service.engine.snapshot import load_snapshot
from slipkb.service.kb.paths import content_hash, kb_paths

RANKINGS = "detector_rankings.ttl"  # the detector rankings per motion context


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    folder = tmp_path / "cache"
    monkeypatch.setenv("SLIPKB_CACHE_DIR", str(folder))
    return folder


def _cache_file(kb: Path) -> Path:
    return disk_cache._path(content_hash(kb_paths(kb)))


def test_an_unchanged_knowledge_base_comes_from_the_cache(tmp_path: Path, cache: Path) -> None:
    kb = copy_kb(tmp_path)
    first = load_snapshot(kb)
    assert "load" in first.timings and _cache_file(kb).is_file()
    second = load_snapshot(kb)
    assert set(second.timings) == {"cache"}  # no Turtle read, no SHACL, no checks
    assert second.kb == first.kb and second.kb_hash == first.kb_hash
    for motion in first.motions():
        for task in first.tasks():
            a, b = first.decide(motion, task), second.decide(motion, task)
            assert (a.detector, a.controller, a.explanation) == (
                b.detector, b.controller, b.explanation)


def test_a_changed_file_is_read_and_checked_again(tmp_path: Path, cache: Path) -> None:
    kb = copy_kb(tmp_path)
    before = load_snapshot(kb)
    assert before.decide("move_base", "hand_over").detector == "combined_slip_detector"
    # The tactile detector's rank for move_base changes from 2 to 9.
    rankings = kb / "ontology" / RANKINGS
    ranking = (
        "slip:rankedComponent cob:tactile_slip_detector ;\n    slip:forContext cob:move_base ;"
    )
    edit(rankings, f"{ranking}\n    slip:rank 2 ;", f"{ranking}\n    slip:rank 9 ;")
    after = load_snapshot(kb)
    assert "load" in after.timings  # a miss: the whole gate ran
    assert after.kb_hash != before.kb_hash
    rank = {r.subject: r.rank for r in after.kb.detector_rankings if r.context == "move_base"}
    assert rank["tactile_slip_detector"] == 9


@pytest.mark.parametrize(
    "spoil",
    [
        pytest.param(lambda text: text[: len(text) // 2], id="truncated"),
        pytest.param(lambda text: text.replace('"checked":["ranked"]', '"checked":[]'),
                     id="edited (its digest no longer matches)"),
        pytest.param(lambda text: "not json {", id="not JSON"),
    ],
)
def test_a_spoiled_cache_file_is_ignored_and_rebuilt(
    tmp_path: Path, cache: Path, spoil: object
) -> None:
    kb = copy_kb(tmp_path)
    expected = load_snapshot(kb).decide("hold", "place")
    path = _cache_file(kb)
    path.write_text(spoil(path.read_text(encoding="utf-8")), encoding="utf-8")  # type: ignore[operator]
    again = load_snapshot(kb)
    assert "load" in again.timings  # not trusted: read and checked again
    assert again.decide("hold", "place").detector == expected.detector
    assert disk_cache.read(again.kb_hash) is not None  # and cached anew


def test_a_cache_written_by_another_slipkb_is_ignored(tmp_path: Path, cache: Path) -> None:
    kb = copy_kb(tmp_path)
    load_snapshot(kb)
    path = _cache_file(kb)
    document = json.loads(path.read_text(encoding="utf-8"))
    document["payload"]["code"] = "another-version"
    document["digest"] = disk_cache._digest(document["payload"])
    path.write_text(json.dumps(document), encoding="utf-8")
    assert disk_cache.read(content_hash(kb_paths(kb))) is None
    assert "load" in load_snapshot(kb).timings


def test_a_cache_file_builds_only_the_knowledge_base_classes(tmp_path: Path, cache: Path) -> None:
    """JSON that names any other class (a gadget an attacker would use) is refused."""
    kb = copy_kb(tmp_path)
    load_snapshot(kb)
    path = _cache_file(kb)
    document = json.loads(path.read_text(encoding="utf-8"))
    document["payload"]["kb"] = {"@": "Popen", "args": "touch /tmp/pwned"}
    document["digest"] = disk_cache._digest(document["payload"])
    path.write_text(json.dumps(document), encoding="utf-8")
    assert disk_cache.read(content_hash(kb_paths(kb))) is None


def test_an_unwritable_cache_folder_only_means_no_cache(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("", encoding="utf-8")
    monkeypatch.setenv("SLIPKB_CACHE_DIR", str(blocker / "cache"))
    kb = copy_kb(tmp_path)
    assert load_snapshot(kb).decide("hold", "carry").detector is not None


def test_the_cache_keeps_the_newest_files_only(cache: Path) -> None:
    from slipkb.service.kb.synthetic import paper_kb

    kb = paper_kb()
    for i in range(disk_cache.KEEP + 3):
        disk_cache.write(f"hash{i:04d}", kb, ["ranked"])
    kept = sorted(p.name for p in cache.glob("kb-*.json"))
    assert len(kept) == disk_cache.KEEP
    assert disk_cache.read(f"hash{disk_cache.KEEP + 2:04d}") is not None  # the newest stays
