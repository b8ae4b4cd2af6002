"""The clingo boundary refuses unsafe rules and locates clingo's errors."""

from __future__ import annotations

import pytest
from slipkb.ontology.errors import RuleError
from slipkb.service.engine.asp import check_rules, rules_from_texts, solve

GOOD = "p(1).\n#show p/1.\n"


def refused(texts: dict[str, str]) -> list[str]:
    with pytest.raises(RuleError) as info:
        rules_from_texts(texts, "rules")
    return [str(p) for p in info.value.problems]


def test_script_block_is_refused_with_file_and_line() -> None:
    messages = refused({"x.lp": "p(1).\n\n#script (python)\nimport os\n#end.\n"})
    assert messages == [
        "rules/x.lp:3: [asp_script] #script blocks are refused: rules may not run Python or "
        "Lua code"
    ]


@pytest.mark.parametrize(
    "target",
    ['"/etc/passwd"', '"../outside.lp"', '"sub/../../outside.lp"', "<incmode>", '"missing.lp"'],
)
def test_include_outside_the_rules_folder_is_refused(target: str) -> None:
    messages = refused({"x.lp": f"p(1).\n#include {target}.\n", "y.lp": GOOD})
    assert len(messages) == 1
    assert messages[0].startswith("rules/x.lp:2: [asp_include]")
    assert target in messages[0]


def test_directives_in_comments_and_strings_are_harmless() -> None:
    text = '% #script (python)\n%* #include "/etc/passwd". *%\nq("#script").\n' + GOOD
    rules = rules_from_texts({"x.lp": text})
    result = solve(rules, ["x.lp"], "")
    assert [str(s) for s in result.symbols] == ["p(1)"]


def test_include_inside_the_folder_is_resolved_by_slipkb() -> None:
    rules = rules_from_texts({"main.lp": '#include "lib/base.lp".\nq :- p(1).\n#show q/0.\n',
                              "lib/base.lp": "p(1)."})
    assert [f.name for f in rules.closure(["main.lp"])] == ["lib/base.lp", "main.lp"]
    assert [str(s) for s in solve(rules, ["main.lp"], "").symbols] == ["q"]


def test_include_cycle_is_refused() -> None:
    messages = refused({"a.lp": '#include "b.lp".\n', "b.lp": '#include "a.lp".\n'})
    assert any("[asp_include] #include cycle" in m for m in messages)


def test_syntax_error_has_file_and_line() -> None:
    rules = rules_from_texts({"x.lp": "p(1).\nq(X :- p(X).\n"})
    problems = check_rules(rules)
    assert len(problems) == 1
    first = problems[0]
    assert (first.file, first.line, first.check) == ("rules/x.lp", 2, "asp_syntax")
    assert "syntax error" in problems[0].message
    with pytest.raises(RuleError) as info:
        solve(rules, ["x.lp"], "")
    assert info.value.problems[0].line == 2


def test_unsafe_variable_is_located_in_its_file() -> None:
    rules = rules_from_texts({"a.lp": GOOD, "b.lp": "p(1).\n\nr(X) :- p(Y).\n"})
    with pytest.raises(RuleError) as info:
        solve(rules, ["a.lp", "b.lp"], "")
    first = info.value.problems[0]
    assert (first.file, first.line) == ("rules/b.lp", 3)
    assert "unsafe" in first.message and "'X' is unsafe" in first.message


def test_solving_is_bounded_in_time() -> None:
    # 11 pigeons in 10 holes: unsatisfiable and exponentially hard for the solver.
    hard = (
        "pigeon(1..11). hole(1..10).\n"
        "1 { in(P,H) : hole(H) } 1 :- pigeon(P).\n"
        ":- in(P1,H), in(P2,H), P1 < P2.\n"
    )
    rules = rules_from_texts({"hard.lp": hard})
    with pytest.raises(RuleError) as info:
        solve(rules, ["hard.lp"], "", timeout=0.3)
    assert info.value.problems[0].check == "asp_timeout"


def test_grounding_is_bounded_in_time() -> None:
    # A join of 300^3 combinations that yields nothing: seconds of grounding, little memory.
    slow = "q(1..300).\nr :- q(X), q(Y), q(Z), X+Y+Z < 0.\n"
    rules = rules_from_texts({"slow.lp": slow})
    with pytest.raises(RuleError) as info:
        solve(rules, ["slow.lp"], "", timeout=0.05)
    assert info.value.problems[0].check == "asp_timeout"
    assert "grounding" in info.value.problems[0].message


def test_hard_constraint_without_answer_is_reported() -> None:
    rules = rules_from_texts({"x.lp": "p(1).\n:- p(1).\n"})
    with pytest.raises(RuleError) as info:
        solve(rules, ["x.lp"], "")
    assert info.value.problems[0].check == "asp_unsat"
