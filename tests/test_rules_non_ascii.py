"""A rules file with a non-ASCII character outside comments and strings is refused with its
file and line, before clingo sees it: clingo's lexer error about such a character aborted the
whole process (found by the Schemathesis run, a PUT of a rules file).

Each refusal is checked in this process on purpose: were the text to reach clingo, the test
run itself would abort.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from kb_fixtures import copy_kb
from slipkb.ontology.errors import RuleError
from slipkb.service.engine.asp import check_rules, rules_from_texts
from slipkb.service.http.app import create_app
from slipkb.service.http.settings import Settings


@pytest.mark.parametrize(
    ("text", "line"),
    [("a(é).\n", 1), ("a.\nb :- a.\naé.\n", 3), ("a\u00a0:- b.\n", 1), ("\u200b", 1)],
    ids=["in-a-term", "third-line", "no-break-space", "zero-width-space"],
)
def test_non_ascii_outside_strings_is_refused_with_its_line(text: str, line: int) -> None:
    with pytest.raises(RuleError) as refused:
        rules_from_texts({"x.lp": text})
    (problem,) = refused.value.problems
    assert problem.check == "asp_syntax"
    assert problem.line == line
    assert "outside a comment or a string" in problem.message


def test_non_ascii_in_comments_and_strings_is_fine() -> None:
    ruleset = rules_from_texts({"x.lp": '% é comment\n%* ü block *%\nlabel("café").\n'})
    assert check_rules(ruleset) == []


def test_a_rules_file_put_over_http_is_refused_and_the_service_lives_on(tmp_path: Path) -> None:
    settings = Settings(kb_dir=copy_kb(tmp_path), owl_check=False, gate_process=False)
    with TestClient(create_app(settings)) as client:
        etag = client.get("/v1/kb").headers["ETag"]
        answer = client.put(
            "/v1/kb/files/rules/extra.lp", content="aé.\n".encode(),
            headers={"If-Match": etag, "Content-Type": "text/plain"},
        )
        assert answer.status_code == 422
        assert any("U+00E9" in e["message"] for e in answer.json()["errors"])
        assert client.get("/v1/ready").status_code == 200
