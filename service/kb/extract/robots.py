"""Robots read from the graph, and the names checked for uniqueness once everything is read.

Values are keyed by local name, so two IRIs with one local name (in different namespaces) would
silently merge; and detectors, components, controllers and contexts share one name space in the
ASP facts, so one name must not mean two kinds of thing either.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from slipkb.ontology.errors import Problem
from slipkb.ontology.model import Robot
from slipkb.service.kb.extract.reader import Reader
from slipkb.service.kb.loader import local_name
from slipkb.service.kb.vocab import SLIP


def robots(reader: Reader) -> tuple[Robot, ...]:
    """Every ``slip:Robot`` with its sensors (sorted), sorted by name."""
    return tuple(
        Robot(
            name=local_name(node),
            sensors=tuple(
                sorted(local_name(s) for s in reader.graph.objects(node, SLIP.hasSensor))
            ),
            label=reader.label(node),
        )
        for node in reader.instances(SLIP.Robot)
    )


def unique_names(reader: Reader, groups: Iterable[tuple[str, Iterable[Any]]]) -> None:
    """Report two values of one kind with one name.

    Args:
        reader: The shared reader; problems go to it.
        groups: Pairs of a kind ("data type", ...) and the values of that kind, each with a
            ``name``.
    """
    for kind, items in groups:
        seen: set[str] = set()
        for item in items:
            if item.name in seen:
                reader.problems.append(
                    Problem(
                        check="duplicate_name",
                        message=f"two {kind}s are named {item.name!r} (in different "
                        "namespaces); names must be unique",
                        subject=item.name,
                    )
                )
            seen.add(item.name)


def unique_across(reader: Reader, items: Iterable[Any]) -> None:
    """Detectors, components, controllers and contexts share one name space in ASP facts.

    Args:
        reader: The shared reader; problems go to it.
        items: The values, each with a ``name``; its kind is its type's name.
    """
    owners: dict[str, str] = {}
    for item in items:
        kind = type(item).__name__
        other = owners.get(item.name)
        if other is not None and other != kind:
            where = reader.loaded.locate(item.name)
            reader.problems.append(
                Problem(
                    check="duplicate_name",
                    message=f"{item.name!r} names both a {other} and a {kind}; "
                    "one name must mean one thing",
                    file=where[0] if where else None,
                    line=where[1] if where else None,
                    subject=item.name,
                )
            )
        owners.setdefault(item.name, kind)
