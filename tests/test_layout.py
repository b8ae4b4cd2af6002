"""The installed distribution finds its default knowledge base (ontology and rules)."""

from importlib import resources


def test_default_ontology_and_rules_are_package_data() -> None:
    ontology = {p.name for p in resources.files("slipkb.ontology").iterdir()}
    rules = {p.name for p in resources.files("slipkb.rules").iterdir()}
    assert any(name.endswith(".ttl") for name in ontology)
    assert "interface.lp" in rules
