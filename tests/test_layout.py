"""The house keeps its plan: package data where the loader looks, and the arrows between rooms.

The arrows are the import-linter contracts of ``pyproject.toml`` (``docs/architecture.md``
draws them); ``lint-imports`` checks them here and in CI. A new subpackage must be given its
place in a layers contract, or this test says where it is missing.
"""

from __future__ import annotations

import subprocess
import sys
import tomllib
from importlib import resources
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


def test_default_ontology_and_rules_are_package_data() -> None:
    ontology = {p.name for p in resources.files("slipkb.ontology").iterdir()}
    rules = {p.name for p in resources.files("slipkb.rules").iterdir()}
    assert any(name.endswith(".ttl") for name in ontology)
    assert "interface.lp" in rules


def _contracts() -> list[dict[str, object]]:
    config = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    contracts: list[dict[str, object]] = config["tool"]["importlinter"]["contracts"]
    return contracts


@pytest.mark.parametrize("folder", ["service", "detectors"])
def test_every_subpackage_has_a_place_in_the_layers(folder: str) -> None:
    subpackages = {p.name for p in (REPO / folder).iterdir() if (p / "__init__.py").is_file()}
    placed: set[str] = set()
    for contract in _contracts():
        if contract["type"] != "layers":
            continue
        for layer in contract["layers"]:  # type: ignore[attr-defined]
            for module in str(layer).replace(":", "|").split("|"):
                parts = module.strip().split(".")
                if parts[:2] == ["slipkb", folder] and len(parts) == 3:
                    placed.add(parts[2])
    missing = sorted(subpackages - placed)
    assert not missing, f"{folder}/: no layers contract in pyproject.toml places {missing}"


def test_the_import_contracts_hold() -> None:
    """Domain code never imports the web framework, the runtime no simulator, no cycles."""
    lint = Path(sys.executable).with_name("lint-imports")
    run = subprocess.run(
        [str(lint), "--no-cache", "pyproject.toml"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stdout + run.stderr
