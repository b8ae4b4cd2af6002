"""More than a hundred invalid changes, each refused with a located message, and after each
the same live revision, the same answers, and byte-identical files and history."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from kb_fixtures import copy_kb
from slipkb.service.http.app import create_app
from slipkb.service.http.settings import Settings
from slipkb.service.kb.paths import kb_paths
from slipkb.service.kb.revisions import kb_files

QUESTIONS = [
    {"motion": "move_base", "task": "hand_over"},
    {"motion": "hold", "task": "carry", "sensors": ["wrench_sensor"]},
    {"motion": "grasp", "task": "pick", "strategy": "expected_cost"},
]
RANKINGS = "ontology/detector_rankings.ttl"  # the detector rankings per motion context
LP_FILES = ["admissible", "consistency", "coverage", "expected_cost", "fixed", "interface",
            "ranked"]


@dataclass(frozen=True)
class Bad:
    """One invalid change: the request, the status it gets, where its problem is located."""

    label: str
    method: str
    path: str
    status: int
    located: str  # a substring of some error's field
    body: Any = None
    content: bytes | None = None
    etag: str | None = "current"  # "current", None (no If-Match), or a literal value
    params: dict[str, str] = field(default_factory=dict)


@dataclass
class Live:
    client: TestClient
    root: Path
    etag: str
    answers: list[Any]
    tree: str
    files: dict[str, bytes]


def tree_digest(root: Path) -> str:
    """Every file under ``root``, history included, as one hash."""
    digest = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Live]:
    root = copy_kb(tmp_path_factory.mktemp("invalid"))
    with TestClient(create_app(Settings(kb_dir=root, owl_check=False))) as client:
        files = {}
        for entry in client.get("/v1/kb").json()["files"]:
            files[entry["path"]] = client.get(f"/v1/kb/files/{entry['path']}").content
        yield Live(client, root, client.get("/v1/kb").headers["etag"], answers(client),
                   tree_digest(root), files)


def answers(client: TestClient) -> list[Any]:
    return [client.post("/v1/decide", json=q).json() for q in QUESTIONS]


def insert_line(text: bytes, line: int, what: bytes) -> bytes:
    lines = text.split(b"\n")
    return b"\n".join([*lines[:line], what, *lines[line:]])


def bad_changes(files: dict[str, bytes]) -> list[Bad]:
    out: list[Bad] = []
    # Broken Turtle: a line that is no statement, at many places of four files.
    for name, every in (("care_o_bot3", 25), ("detector_rankings", 25), ("slipkb", 40),
                        ("motion_space", 20)):
        path = f"ontology/{name}.ttl"
        lines = files[path].count(b"\n")
        for at in range(0, lines, every):
            out.append(Bad(f"turtle {name}:{at}", "PUT", f"/v1/kb/files/{path}", 422,
                           f"{path}:", content=insert_line(files[path], at,
                                                           b"this is not turtle")))
    for path, old, new in (
        (RANKINGS, b"slip:rank 1 ;", b"slip:rank 1 ; slip:rank ;"),
        (RANKINGS, b"cob:ranking_", b"cob:ranking_ <"),
        ("ontology/slipkb.ttl", b"@prefix", b"@prefix broken"),
    ):
        out.append(Bad(f"turtle edit {old!r}", "PUT", f"/v1/kb/files/{path}", 422, path,
                       content=files[path].replace(old, new, 1)))
    # Violated shapes: a rank that is no integer, a ranking without its component.
    out.append(Bad("shape: rank is a string", "PUT", f"/v1/kb/files/{RANKINGS}",
                   422, "", content=files[RANKINGS].replace(
                       b"slip:rank 1 ;", b'slip:rank "first" ;', 1)))
    out.append(Bad("shape: ranking without component", "PUT",
                   f"/v1/kb/files/{RANKINGS}", 422, "",
                   content=files[RANKINGS].replace(
                       b"    slip:rankedComponent cob:combined_slip_detector ;\n", b"", 1)))
    out.append(Bad("shape: a negative rank", "PUT", f"/v1/kb/files/{RANKINGS}",
                   422, "", content=files[RANKINGS].replace(
                       b"slip:rank 2 ;", b"slip:rank -2 ;", 1)))
    # Broken ASP: a syntax error and an unsafe rule in every rules file.
    for name in LP_FILES:
        path = f"rules/{name}.lp"
        for label, text in (("syntax", b"\nbroken rule :- .\n"),
                            ("no dot", b"\nfoo(X) :- bar(X)\n"),
                            ("unsafe", b"\nunsafe_head(X) :- not unsafe_body(X).\n")):
            out.append(Bad(f"asp {label} {name}", "PUT", f"/v1/kb/files/{path}", 422, path,
                           content=files[path] + text))
    out.append(Bad("asp new file", "PUT", "/v1/kb/files/rules/extra.lp", 422, "rules/extra.lp",
                   content=b"p(X) :- q(.\n"))
    # A motion context left without an admissible detector.
    for motion in ("grasp", "hold", "move_base", "release"):
        changes = [{"op": "remove_detector_rank", "detector": d, "motion": motion}
                   for d in ("combined_slip_detector", "force_slip_detector",
                             "tactile_slip_detector")]
        out.append(Bad(f"no detector for {motion}", "POST", "/v1/kb/changes", 422, "",
                       body={"changes": changes}))
    # Failing decision cases.
    out.append(Bad("swap move_base ranks", "POST", "/v1/kb/changes", 422, "rules/cases.toml:",
                   body={"changes": [
                       {"op": "set_detector_rank", "detector": "tactile_slip_detector",
                        "motion": "move_base", "rank": 1},
                       {"op": "set_detector_rank", "detector": "combined_slip_detector",
                        "motion": "move_base", "rank": 2}]}))
    for i, (motion, task) in enumerate([("grasp", "pick"), ("hold", "carry"),
                                        ("release", "place"), ("move_base", "hand_over"),
                                        ("hold", "hand_over")]):
        out.append(Bad(f"wrong case {motion}/{task}", "POST", "/v1/kb/changes", 422,
                       "rules/cases.toml:", body={"changes": [
                           {"op": "add_case", "name": f"wrong_{i}", "motion": motion,
                            "task": task, "detector": "none", "controller": "none"}]}))
    out.append(Bad("cases file not toml", "PUT", "/v1/kb/files/rules/cases.toml", 422,
                   "rules/cases.toml", content=files["rules/cases.toml"] + b"\n[[case]\n"))
    # Paths outside the knowledge base.
    for path in ("%2E%2E/etc/passwd", "ontology/x.txt", "rules/x.py", "other/x.ttl",
                 "ontology/sub/x.ttl", "rules/a/b/c.lp", "ontology/%2E%2E/rules/x.lp",
                 ".git/config"):
        out.append(Bad(f"path {path}", "PUT", f"/v1/kb/files/{path}", 422, "path",
                       content=b"% x\n"))
    out.append(Bad("delete a missing file", "DELETE", "/v1/kb/files/rules/none.lp", 422, "path"))
    out.append(Bad("delete the ontology's schema", "DELETE", "/v1/kb/files/ontology/slipkb.ttl",
                   422, ""))
    # If-Match missing, stale or not an ETag, on every write.
    writes = [("PUT", "/v1/kb/files/rules/note.lp", None, b"% note\n"),
              ("DELETE", "/v1/kb/files/rules/fixed.lp", None, None),
              ("POST", "/v1/kb/changes", {"changes": [
                  {"op": "set_parameter", "component": "force_slip_detector",
                   "name": "threshold", "value": 2.0}]}, None),
              ("POST", "/v1/kb/rollback", {"kb_revision": 1}, None)]
    for method, path, body, content in writes:
        out.append(Bad(f"no If-Match {method} {path}", method, path, 428, "If-Match",
                       body=body, content=content, etag=None))
        for tag in ('"kb-0-b25341396fe2"', '"kb-99-abc"', "W/\"kb-7-x\"", "*", "garbage"):
            out.append(Bad(f"If-Match {tag} {method} {path}", method, path, 412, "If-Match",
                           body=body, content=content, etag=tag))
    # Structured edits that cannot be made.
    for label, change in (
        ("unknown detector", {"op": "set_detector_rank", "detector": "nope", "motion": "hold",
                              "rank": 1}),
        ("unknown motion", {"op": "set_detector_rank", "detector": "force_slip_detector",
                            "motion": "fly", "rank": 1}),
        ("unknown task", {"op": "set_controller_rank", "controller": "place_controller",
                          "task": "dance", "rank": 1}),
        ("no such ranking", {"op": "remove_controller_rank", "controller": "place_controller",
                             "task": "carry"}),
        ("unknown parameter", {"op": "set_parameter", "component": "force_slip_detector",
                               "name": "nope", "value": 1}),
        ("parameter of another kind", {"op": "set_parameter", "component":
                                       "force_slip_detector", "name": "threshold",
                                       "value": "high"}),
        ("task context taken", {"op": "add_task_context", "name": "carry", "miss_cost": 1,
                                "false_alarm_cost": 1}),
        ("case name taken", {"op": "add_case", "name": "release_place_picks_force",
                             "motion": "grasp", "task": "pick", "detector": "none",
                             "controller": "none"}),
        ("no such case", {"op": "remove_case", "name": "never_written"}),
    ):
        out.append(Bad(f"change: {label}", "POST", "/v1/kb/changes", 422, "changes.0.",
                       body={"changes": [change]}))
    for label, body in (
        ("unknown op", {"changes": [{"op": "rename_everything"}]}),
        ("extra field", {"changes": [{"op": "remove_case", "name": "x", "force": True}]}),
        ("rank 0", {"changes": [{"op": "set_detector_rank", "detector": "force_slip_detector",
                                 "motion": "hold", "rank": 0}]}),
        ("rank a string", {"changes": [{"op": "set_detector_rank", "detector":
                                        "force_slip_detector", "motion": "hold", "rank": "1"}]}),
        ("no changes", {"changes": []}),
        ("101 changes", {"changes": [{"op": "remove_case", "name": "x"}] * 101}),
        ("not a list", {"changes": "all"}),
        ("bad name", {"changes": [{"op": "remove_case", "name": "../x"}]}),
        ("rollback to 0", {"kb_revision": 0}),
    ):
        path = "/v1/kb/rollback" if label.startswith("rollback") else "/v1/kb/changes"
        out.append(Bad(f"malformed: {label}", "POST", path, 422, "", body=body))
    out.append(Bad("rollback to a revision that is not there", "POST", "/v1/kb/rollback", 404,
                   "kb_revision", body={"kb_revision": 99}))
    out.append(Bad("not UTF-8", "PUT", "/v1/kb/files/rules/note.lp", 422, "body",
                   content=b"% \xff\xfe\n"))
    out.append(Bad("too large", "PUT", "/v1/kb/files/rules/note.lp", 413, "body",
                   content=b"%" * (4 * 1024 * 1024 + 1)))
    out.append(Bad("bad author", "PUT", "/v1/kb/files/rules/note.lp", 422, "X-Slipkb-Author",
                   content=b"% a\n", params={"author": "<script>"}))
    return out


BAD = bad_changes(kb_files(kb_paths(None).ontology_dir.parent))


def test_there_are_more_than_a_hundred() -> None:
    assert len(BAD) > 100
    assert len({b.label for b in BAD}) == len(BAD)


@pytest.mark.parametrize("bad", BAD, ids=[b.label for b in BAD])
def test_an_invalid_change_is_refused_located_and_changes_nothing(live: Live, bad: Bad) -> None:
    headers = {}
    if bad.etag == "current":
        headers["If-Match"] = live.etag
    elif bad.etag is not None:
        headers["If-Match"] = bad.etag
    if "author" in bad.params:
        headers["X-Slipkb-Author"] = bad.params["author"]
    kwargs: dict[str, Any] = {"headers": headers, "params": {"message": bad.label}}
    if bad.body is not None:
        kwargs["content"] = json.dumps(bad.body).encode()
        headers["Content-Type"] = "application/json"
    elif bad.content is not None:
        kwargs["content"] = bad.content
    response = live.client.request(bad.method, bad.path, **kwargs)
    assert response.status_code == bad.status, response.text
    problem = response.json()
    assert response.headers["content-type"].startswith("application/problem+json")
    assert problem["detail"]
    errors = problem.get("errors", [])
    if bad.status != 404:
        assert errors, problem
        assert any(bad.located in e["field"] for e in errors), errors
        assert all(e["message"] for e in errors)
    # Nothing changed: the live revision, its answers, every file and the history.
    assert live.client.get("/v1/kb").headers["etag"] == live.etag
    assert answers(live.client) == live.answers
    assert tree_digest(live.root) == live.tree
