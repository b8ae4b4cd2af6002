"""Motion and task contexts, and the rankings of detectors and controllers for them.

What is checked here is what building the values needs (costs and counts are non-negative
integers, a rank is a positive integer). Whether a ranking names a known context, and duplicate
ranks, are relations between values, checked later by the ASP consistency rules; so a ranking
for an unknown context is passed through here, by name.
"""

from __future__ import annotations

from rdflib.namespace import DCTERMS
from rdflib.term import Literal, Node
from slipkb.ontology.model import MotionArbitration, MotionContext, Ranking, TaskContext
from slipkb.service.kb.extract.reader import Reader
from slipkb.service.kb.loader import local_name
from slipkb.service.kb.vocab import SLIP


def motion_contexts(reader: Reader) -> tuple[MotionContext, ...]:
    """Every ``slip:MotionContext``, sorted by name.

    ``slip:commanded`` counts only as the boolean true; any other value is the SHACL shape's
    to report (MotionContextShape), so it is not reported twice.
    """
    return tuple(
        MotionContext(
            name=local_name(m),
            label=reader.label(m),
            commanded=any(
                isinstance(v, Literal) and v.toPython() is True
                for v in reader.graph.objects(m, SLIP.commanded)
            ),
        )
        for m in reader.instances(SLIP.MotionContext)
    )


def task_contexts(reader: Reader) -> tuple[TaskContext, ...]:
    """Every ``slip:TaskContext`` with its miss and false-alarm costs, sorted by name.

    Args:
        reader: The shared reader; problems go to it.

    Returns:
        The task contexts whose two costs could be read.
    """
    result = []
    for node in reader.instances(SLIP.TaskContext):
        miss = reader.integer(node, SLIP.missCost, minimum=0)
        false_alarm = reader.integer(node, SLIP.falseAlarmCost, minimum=0)
        if miss is None or false_alarm is None:
            continue
        result.append(
            TaskContext(
                name=local_name(node),
                miss_cost=miss,
                false_alarm_cost=false_alarm,
                label=reader.label(node),
            )
        )
    return tuple(result)


def rankings(
    reader: Reader, detectors: set[str], controllers: set[str]
) -> tuple[tuple[Ranking, ...], tuple[Ranking, ...]]:
    """Every ``slip:ContextRanking``, split into detector and controller rankings.

    Args:
        reader: The shared reader; problems go to it.
        detectors: The names of the detectors read.
        controllers: The names of the controllers read.

    Returns:
        The detector rankings and the controller rankings, each sorted by context, subject
        and rank.
    """
    for_detectors: list[Ranking] = []
    for_controllers: list[Ranking] = []
    for node in reader.instances(SLIP.ContextRanking):
        subject = reader.one_iri(node, SLIP.rankedComponent)
        context = reader.one_iri(node, SLIP.forContext)
        rank = reader.integer(node, SLIP.rank, minimum=1)
        counts = [
            reader.integer(node, prop, required=False, minimum=0)
            for prop in (
                SLIP.falsePositives,
                SLIP.negativeTrials,
                SLIP.truePositives,
                SLIP.positiveTrials,
            )
        ]
        if subject is None or context is None or rank is None:
            continue
        ranking = Ranking(
            subject=local_name(subject),
            context=local_name(context),
            rank=rank,
            false_positives=counts[0],
            negative_trials=counts[1],
            true_positives=counts[2],
            positive_trials=counts[3],
            source=provenance(reader, node),
        )
        # Which list it goes to follows the ranked thing; an unknown context is left for
        # the ASP consistency check (unknown_context), which reports it with its location.
        if ranking.subject in detectors:
            for_detectors.append(ranking)
        elif ranking.subject in controllers:
            for_controllers.append(ranking)
        elif reader.is_a(context, SLIP.MotionContext):
            for_detectors.append(ranking)
        elif reader.is_a(context, SLIP.TaskContext):
            for_controllers.append(ranking)
        else:
            reader.fail(
                node,
                f"ranking {local_name(node)} ranks {ranking.subject}, which is "
                f"neither a detector ({', '.join(sorted(detectors))}) nor a "
                f"controller ({', '.join(sorted(controllers))})",
                check="unknown_name",
            )
    key = _ranking_key
    return tuple(sorted(for_detectors, key=key)), tuple(sorted(for_controllers, key=key))


def provenance(reader: Reader, node: Node) -> str:
    """Where a ranking comes from: source, provenance, robots measured on and date, "; "-joined."""
    parts = [reader.text(node, DCTERMS.source), reader.text(node, SLIP.provenance)]
    robots = sorted(
        reader.label(r) or local_name(r) for r in reader.graph.objects(node, SLIP.measuredOn)
    )
    if robots:
        parts.append("robot " + ", ".join(robots))
    parts.append(reader.text(node, DCTERMS.created))
    return "; ".join(p for p in parts if p)


def _ranking_key(r: Ranking) -> tuple[str, str, int]:
    return (r.context, r.subject, r.rank)


def motion_arbitration(reader: Reader, motions: set[str]) -> MotionArbitration:
    """The knowledge base's ``slip:MotionArbitration`` (the built-in default when it has none).

    The values' kinds and ranges are the SHACL shape's to report (MotionArbitrationShape); a
    second arbitration, or a rest context that is not a motion context, is reported here.
    """
    nodes = reader.instances(SLIP.MotionArbitration)
    if not nodes:
        return MotionArbitration()
    for extra in nodes[1:]:
        reader.fail(
            extra,
            f"{reader.describe(extra)}: a knowledge base has at most one slip:MotionArbitration; "
            f"{reader.describe(nodes[0])} is one already",
        )
    node = nodes[0]
    default = MotionArbitration()
    precedence = reader.text(node, SLIP.precedence)
    on_contradiction = reader.text(node, SLIP.onContradiction)
    confirm = reader.number(node, SLIP.confirmWithin, required=False)
    grace = reader.number(node, SLIP.commandGrace, required=False)
    rest_node = reader.one_iri(node, SLIP.restContext, required=False)
    rest = local_name(rest_node) if rest_node is not None else default.rest
    if rest_node is not None and rest not in motions:
        reader.fail(
            node,
            f"{reader.describe(node)}: slip:restContext {rest} is not a motion context; "
            f"known: {', '.join(sorted(motions))}",
        )
    return MotionArbitration(
        precedence="monitor" if precedence == "monitor" else "command",
        confirm_within=confirm if confirm is not None and confirm > 0 else default.confirm_within,
        grace=grace if grace is not None and grace >= 0 else default.grace,
        on_contradiction="keep" if on_contradiction == "keep" else "monitor",
        rest=rest,
        name=local_name(node),
    )
