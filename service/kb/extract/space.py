"""The conceptual space read from the graph: weighted domains of dimensions, and prototypes.

A knowledge base has at most one ``slip:ConceptualSpace``. Domain and dimension indices give
the order of the coordinates, so they must run 0..n-1; a prototype is of a known motion context
and gives each dimension at most once. A dimension may say what it measures (``slip:joint``,
``slip:feature``, ``slip:window``: :class:`~slipkb.ontology.model.Feature`); one that does not
is the velocity of the joint of its local name. Its values are put in dimension order, so
equal graphs give equal spaces.
"""

from __future__ import annotations

from types import MappingProxyType

from rdflib.term import URIRef
from slipkb.ontology.model import (
    FEATURE_KINDS,
    VELOCITY,
    ConceptualSpace,
    Domain,
    Feature,
    Prototype,
)
from slipkb.service.kb.extract.reader import MISSING, Reader
from slipkb.service.kb.loader import local_name
from slipkb.service.kb.vocab import SLIP


def conceptual_space(reader: Reader, motion_contexts: set[str]) -> ConceptualSpace | None:
    """The one conceptual space, or None when there is none (or, with a Problem, several).

    Args:
        reader: The shared reader; problems go to it.
        motion_contexts: The names of the motion contexts read.

    Returns:
        The space with its domains in index order and its prototypes sorted by name.
    """
    spaces = reader.instances(SLIP.ConceptualSpace)
    if not spaces:
        return None
    if len(spaces) > 1:
        for space in spaces[1:]:
            reader.fail(
                space,
                f"a knowledge base has one slip:ConceptualSpace; found "
                f"{', '.join(local_name(s) for s in spaces)}",
            )
        return None
    space = spaces[0]
    domains, dimensions, features = _domains(reader, space)
    prototypes = _prototypes(reader, space, dimensions, motion_contexts)
    order = {name: i for i, name in enumerate(n for d in domains for n in d.dimensions)}
    prototypes = [
        Prototype(
            name=p.name,
            concept=p.concept,
            values=MappingProxyType(
                dict(sorted(p.values.items(), key=lambda kv: order.get(kv[0], len(order))))
            ),
        )
        for p in prototypes
    ]
    return ConceptualSpace(
        name=local_name(space),
        domains=tuple(domains),
        prototypes=tuple(prototypes),
        features=MappingProxyType({d: features[d] for d in order if d in features}),
    )


def _domains(
    reader: Reader, space: URIRef
) -> tuple[list[Domain], set[str], dict[str, Feature]]:
    """The space's domains in index order, the names of all their dimensions, and the features
    of the dimensions that say what they measure."""
    domains: list[tuple[int, Domain]] = []
    dimensions: set[str] = set()
    features: dict[str, Feature] = {}
    for domain in reader.graph.objects(space, SLIP.hasDomain):
        index = reader.integer(domain, SLIP.index, minimum=0)
        weight = reader.number(domain, SLIP.weight, required=False)
        dims: list[tuple[int, str]] = []
        for dimension in reader.graph.objects(domain, SLIP.hasDimension):
            d_index = reader.integer(dimension, SLIP.index, minimum=0)
            if isinstance(dimension, URIRef) and d_index is not None:
                name = local_name(dimension)
                if name in dimensions:
                    reader.fail(dimension, f"dimension {name} is in more than one domain")
                dimensions.add(name)
                dims.append((d_index, name))
                feature = _feature(reader, dimension, name)
                if feature is not None:
                    features[name] = feature
        dims.sort()
        if [i for i, _ in dims] != list(range(len(dims))):
            reader.fail(
                domain,
                f"domain {local_name(domain)}: dimension indices must be "
                f"0..{len(dims) - 1}, found {[i for i, _ in dims]}",
            )
        if weight is not None and weight < 0:
            reader.fail(domain, f"domain {local_name(domain)}: weight must not be negative")
        if index is not None:
            domains.append(
                (
                    index,
                    Domain(
                        name=local_name(domain),
                        dimensions=tuple(n for _, n in dims),
                        weight=1.0 if weight is None else weight,
                    ),
                )
            )
    domains.sort(key=lambda item: item[0])
    if [i for i, _ in domains] != list(range(len(domains))):
        reader.fail(
            space,
            f"conceptual space {local_name(space)}: domain indices must be "
            f"0..{len(domains) - 1}, found {[i for i, _ in domains]}",
        )
    return [d for _, d in domains], dimensions, features


def _feature(reader: Reader, dimension: URIRef, name: str) -> Feature | None:
    """What the dimension measures, when it says so (None: its joint's velocity)."""
    joint = reader.one(dimension, SLIP.joint, required=False)
    kind = reader.one(dimension, SLIP.feature, required=False)
    window = reader.number(dimension, SLIP.window, required=False)
    if joint is MISSING and kind is MISSING and window is None:
        return None
    joint_name = name if joint is MISSING else str(joint)
    kind_name = VELOCITY if kind is MISSING else str(kind)
    if kind_name not in FEATURE_KINDS:
        reader.fail(
            dimension,
            f"dimension {name}: slip:feature {kind_name!r} is not a feature; valid: "
            f"{', '.join(FEATURE_KINDS)}",
        )
        return None
    if (kind_name != VELOCITY) != (window is not None):
        reader.fail(
            dimension,
            f"dimension {name}: a {kind_name} feature "
            + ("needs a slip:window in seconds" if window is None else "takes no slip:window"),
        )
        return None
    if window is not None and not window > 0:
        reader.fail(dimension, f"dimension {name}: slip:window must be > 0 s, found {window}")
        return None
    return Feature(joint_name, kind_name, 0.0 if window is None else float(window))


def _prototypes(
    reader: Reader, space: URIRef, dimensions: set[str], motion_contexts: set[str]
) -> list[Prototype]:
    """Every ``slip:Prototype`` of a known motion context, sorted by name, values unordered."""
    prototypes = []
    for node in reader.instances(SLIP.Prototype):
        concept = reader.one_iri(node, SLIP.prototypeOf)
        if concept is not None and local_name(concept) not in motion_contexts:
            reader.fail(
                node,
                f"prototype {local_name(node)} is of {local_name(concept)}, which "
                f"is not a motion context; valid: "
                f"{', '.join(sorted(motion_contexts))}",
            )
            concept = None
        values: dict[str, float] = {}
        for coordinate in reader.graph.objects(node, SLIP.coordinate):
            dim_iri = reader.one_iri(coordinate, SLIP.dimension)
            value = reader.number(coordinate, SLIP.value)
            if dim_iri is None or value is None:
                continue
            d_name = local_name(dim_iri)
            if d_name not in dimensions:
                reader.fail(
                    node,
                    f"prototype {local_name(node)}: {d_name} is not a dimension of "
                    f"{local_name(space)}",
                )
            elif d_name in values:
                reader.fail(node, f"prototype {local_name(node)} gives {d_name} twice")
            else:
                values[d_name] = value
        if concept is not None:
            prototypes.append(
                Prototype(
                    name=local_name(node),
                    concept=local_name(concept),
                    values=MappingProxyType(values),
                )
            )
    return prototypes
