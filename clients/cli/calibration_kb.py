"""``slipkb calibrate --write-kb DIR``: a calibration as a robot's knowledge base.

A knowledge base describes one robot (``ontology/care_o_bot3.ttl`` is the paper's), so a
threshold calibrated on a robot's recordings is written as that robot's knowledge base: a
copy of the given one (``--kb``, default the packaged one) in which

* the detector's parameter takes the recommended value, edited as ``slipkb kb set-param``
  edits it (the value replaced where it is written; comments and layout kept), and
* ``ontology/calibration_<detector>.ttl`` states where the value came from, as the detector's
  ``slip:provenance`` (the data, the date, the rule and the figures), with the same text
  as comments for a reader of the file.

The copy is then checked as ``slipkb validate`` would load it (Turtle, SHACL and extraction)
and the parameter read back, so a written knowledge base is one that loads.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Mapping
from pathlib import Path

from rdflib import Literal
from rdflib.namespace import RDF
from slipkb.clients.cli.history import copy_kb_to
from slipkb.ontology.errors import KnowledgeBaseError, SlipkbError


def write_calibrated_kb(
    target: Path,
    source: Path | None,
    detector: str,
    values: Mapping[str, float | int],
    provenance: list[str],
) -> Path:
    """Write the copy of ``source`` with ``values`` set on ``detector``; returns the new file.

    Args:
        target: a new or empty folder.
        source: the knowledge base to copy (None: the packaged one).
        detector: the detector's full name (``force_slip_detector``).
        values: parameter name -> calibrated value.
        provenance: lines saying where the values came from (data, date, figures).

    Raises:
        SlipkbError: ``target`` is not a new or empty folder, or the copy does not load.
        KnowledgeBaseError: the parameter cannot be set (names what is valid).
    """
    from slipkb.service.kb.changes import SetParameter, apply_changes
    from slipkb.service.kb.extract import extract
    from slipkb.service.kb.loader import load_graph, local_name
    from slipkb.service.kb.shacl import validate_shapes
    from slipkb.service.kb.vocab import SLIP

    copy_kb_to(target, source, "--write-kb")
    changes = [
        SetParameter(op="set_parameter", component=detector, name=name, value=value)
        for name, value in values.items()
    ]
    for rel, content in apply_changes(target, changes).items():
        if content is not None:
            (target / rel).write_bytes(content)
    loaded = load_graph(target / "ontology")
    iri = next(
        (s for s in loaded.graph.subjects(RDF.type, None) if local_name(s) == detector), None
    )
    if iri is None:
        raise SlipkbError(f"{target}: no detector {detector} in the copied knowledge base")
    text = "; ".join(provenance)
    file = target / "ontology" / f"calibration_{detector}.ttl"
    comment = "\n".join(f"# {line}" for line in provenance)
    file.write_text(
        f"# Written by `slipkb calibrate --write-kb` on {dt.date.today().isoformat()}.\n"
        f"{comment}\n\n"
        f"@prefix slip: <{SLIP}> .\n\n"
        f"<{iri}> slip:provenance {Literal(text).n3()} .\n",
        encoding="utf-8",
    )
    loaded = load_graph(target / "ontology")
    problems = validate_shapes(loaded)
    if problems:
        raise KnowledgeBaseError(problems)
    kb = extract(loaded)
    got = kb.detector(detector).parameters
    for name, value in values.items():
        if got.get(name) != value:
            raise SlipkbError(
                f"{target}: {detector}'s {name} reads back as {got.get(name)!r}, not {value!r}"
            )
    return file
