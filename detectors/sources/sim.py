"""The closed-loop simulated world as a worker's source: ``sim:SCRIPT[?stop=SENSOR@T0[-T1]]``
(also ``dead=`` and ``frozen=``, :func:`slipkb.detectors.sim.world.parse_script`).

The world (:mod:`slipkb.detectors.sim.world`) reacts to the grip the controller commands and
waits for the planner's task where its script says so.
"""

from __future__ import annotations

from collections.abc import Iterator

from slipkb.detectors.algorithms.frames import Frame
from slipkb.detectors.algorithms.params import ForceParameters
from slipkb.detectors.sim.world import World, WorldConfig, with_geometry
from slipkb.ontology.model import KnowledgeBase


class SimSource:
    """The closed-loop simulated world (:mod:`.world`) as a source."""

    closed_loop = True
    sensors: tuple[str, ...] = ("tactile_sensor", "wrench_sensor")

    def __init__(self, script: str, *, config: WorldConfig | None = None, seed: int = 0):
        self.spec = f"sim:{script}"
        self.world = World(script, config=config, seed=seed)

    def frames(self, until: float) -> Iterator[Frame]:
        return self.world.advance(until)

    @property
    def done(self) -> bool:
        return self.world.done

    def set_grip(self, grip: float) -> None:
        self.world.set_grip(grip)

    def set_task(self, task: str | None) -> None:
        self.world.set_task(task)

    @property
    def waiting_for(self) -> str | None:
        return self.world.waiting_for


def open_sim(script: str, *, kb: KnowledgeBase | None = None, seed: int = 0) -> SimSource:
    """The simulated world running ``script``, with the grasp geometry of the knowledge base.

    The world takes the ``direction`` and ``grasp_rotation`` of the knowledge base's force
    detector, so the simulated wrench means what the knowledge base says it means.
    """
    config = WorldConfig()
    if kb is not None:
        force = next((d for d in kb.detectors if d.name == "force_slip_detector"), None)
        if force is not None:
            # Through ForceParameters, so the world uses the geometry exactly as the
            # detector reads (and validates) it.
            geometry = ForceParameters.from_detector(force, kb)
            config = with_geometry(
                config, slip_axis=geometry.direction, grasp_rotation=geometry.grasp_rotation
            )
    return SimSource(script, config=config, seed=seed)
