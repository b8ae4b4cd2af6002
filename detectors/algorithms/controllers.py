"""Grasp controllers (§3.4 and §4.1 of the paper): a slip signal in, a grip command out.

A knowledge base's grasp controller names the registered controller algorithm it runs
(``slip:algorithm``); the algorithms, their input types and typed parameters are declared in
:mod:`.catalog` (the one place their defaults are written) and registered through the
``slipkb.controllers`` entry points like any plugin's. :func:`make_controller` builds the
controller a knowledge base names from its resolved parameters and the threshold of the
detector that feeds it. Every controller exposes ``reset(grip=None)`` and
``step(t, slip) -> GripCommand``.

Grip is a normalised command, 0 (open) to 1 (the hand's full grip force); the gripper (real or
:mod:`.world`) turns it into a force. The input ``slip`` of one step is what the active detector
produced for that frame:

* a float: a continuous slip signal (signed for the force detector, >= 0 for the tactile one);
  its magnitude is read relative to the detector's ``threshold``: ``s = |value| / threshold``,
  and ``s >= 1`` is a slip (a detector with an event output has no threshold and sends none);
* a str: a discrete event, ``"slip_up"``, ``"slip_down"`` or ``"slip"`` (direction unknown);
* ``None``: no slip (the combined detector's "n/a", or no detector output this frame).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal, Protocol

from slipkb.detectors.algorithms.catalog import (
    FORCE_MINIMISING,
    RELEASE_ON_SLIP_UP,
    TIGHTEN_ON_SLIP,
)
from slipkb.ontology.algorithms import Catalog, ControllerAlgorithm, load_catalog, resolve
from slipkb.ontology.errors import ControllerError, ParameterError, UnknownNameError
from slipkb.ontology.model import Controller, ParameterValue

Action = Literal["keep", "tighten", "relax", "release"]
SlipInput = float | str | None

EVENTS = ("slip_up", "slip_down", "slip")
#: The longest time step a controller integrates over; a longer gap (a pause, a dropped
#: stream) is treated as this long, so the grip never jumps after an outage.
MAX_DT = 0.1


@dataclass(frozen=True)
class GripCommand:
    """What a controller commands for one step: the grip (0..1) and what it did to it."""

    grip: float
    action: Action


class GraspController(Protocol):
    """The interface every grasp controller implements."""

    name: str
    #: The typed values it runs with (its algorithm's defaults filled in).
    parameters: Mapping[str, ParameterValue]

    def reset(self, grip: float | None = None) -> None:
        """Start over, from ``grip`` (the hand's current command) or from ``min_grip``."""

    def step(self, t: float, slip: SlipInput) -> GripCommand:
        """Consume one detector output at time ``t`` (s) and command the grip."""



class _Base:
    """Shared state: parameters, the current grip and the time of the last step."""

    name = ""
    #: The catalog declaration it implements (its parameters).
    algorithm: ControllerAlgorithm

    def __init__(
        self,
        parameters: Mapping[str, ParameterValue] | None = None,
        *,
        threshold: float | None = 1.0,
    ) -> None:
        self.name = self.algorithm.name
        specs = {spec.name: spec for spec in self.algorithm.parameters}
        try:
            values = resolve(specs, dict(parameters or {}), f"controller {self.name}")
        except ParameterError as exc:
            raise ControllerError(str(exc)) from None
        self.parameters = values
        self.gain = _value(values, "gain")
        self.min_grip = _value(values, "min_grip")
        self.max_grip = _value(values, "max_grip")
        self.max_ratio = _value(values, "max_ratio")
        # Only a releasing controller has a release grip, only a relaxing one a relax rate.
        self.release_grip = _value(values, "release_grip") if "release_grip" in specs else 0.0
        self.relax_rate = _value(values, "relax_rate") if "relax_rate" in specs else 0.0
        if not 0.0 <= self.release_grip <= self.min_grip <= self.max_grip <= 1.0:
            raise ControllerError(
                f"{self.name}: need 0 <= release_grip <= min_grip <= max_grip <= 1, got "
                f"{self.release_grip}, {self.min_grip}, {self.max_grip}"
            )
        if threshold is not None and not threshold > 0.0:
            raise ControllerError(f"{self.name}: detector threshold must be > 0, got {threshold}")
        self.threshold = threshold
        self.grip = self.min_grip
        self.released = False
        self._last_t: float | None = None

    def reset(self, grip: float | None = None) -> None:
        self.grip = self.min_grip if grip is None else min(max(grip, 0.0), self.max_grip)
        self.released = False
        self._last_t = None

    def _dt(self, t: float) -> float:
        dt = 0.0 if self._last_t is None else min(max(t - self._last_t, 0.0), MAX_DT)
        self._last_t = t
        return dt

    def _magnitude(self, slip: SlipInput) -> float:
        """Normalised slip ``s`` (>= 1 is a slip); a discrete event counts as ``s = 1``."""
        if slip is None:
            return 0.0
        if isinstance(slip, str):
            return 1.0 if slip in EVENTS else 0.0
        return abs(float(slip)) / self._scale()

    def _direction(self, slip: SlipInput) -> str | None:
        """``slip_up``/``slip_down``/None; a signed signal is thresholded (§2.1's rule)."""
        if slip is None:
            return None
        if isinstance(slip, str):
            return slip if slip in ("slip_up", "slip_down") else None
        if slip >= self._scale():
            return "slip_up"
        if slip <= -self._scale():
            return "slip_down"
        return None

    def _scale(self) -> float:
        if self.threshold is None:
            raise ControllerError(
                f"{self.name}: got a continuous slip signal but no threshold to read it by; "
                "its detector's output is an event"
            )
        return self.threshold

    def _tighten(self, s: float, dt: float) -> GripCommand:
        before = self.grip
        self.grip = min(self.max_grip, self.grip + self.gain * min(s, self.max_ratio) * dt)
        return GripCommand(self.grip, "tighten" if self.grip > before else "keep")

    def _relax(self, dt: float) -> GripCommand:
        before = self.grip
        self.grip = max(self.min_grip, self.grip - self.relax_rate * dt)
        return GripCommand(self.grip, "relax" if self.grip < before else "keep")

    def _release(self) -> GripCommand:
        if self.released:
            return GripCommand(self.grip, "keep")
        self.released = True
        self.grip = self.release_grip
        return GripCommand(self.grip, "release")


class TightenOnSlipController(_Base):
    """Pick and carry: the grip rises at ``gain * s`` per second while the signal says slip.

    Without slip the grip relaxes slowly (``relax_rate``) toward ``min_grip``, so a tightening
    is kept for a while but not for ever. Signed signals are used by magnitude.
    """

    algorithm = TIGHTEN_ON_SLIP

    def step(self, t: float, slip: SlipInput) -> GripCommand:
        dt = self._dt(t)
        s = self._magnitude(slip)
        return self._tighten(s, dt) if s >= 1.0 else self._relax(dt)


class ReleaseOnSlipUpController(_Base):
    """Hand-over and place: release on ``slip_up``, tighten on ``slip_down``.

    In a hand-over the upward slip is a person pulling the object; in a place (§4.1) it is the
    support pushing the object into the hand as the arm lowers it. Until then the grip is held
    where it is (no relaxing); a downward slip tightens the grip (the object is sliding out).
    Needs the direction: a discrete event, or a signed signal thresholded with the detector's
    threshold. An unsigned slip (no direction) keeps the grip: releasing on it could drop the
    object. Once released the hand stays open until :meth:`reset`.
    """

    algorithm = RELEASE_ON_SLIP_UP

    def step(self, t: float, slip: SlipInput) -> GripCommand:
        dt = self._dt(t)
        if self.released:
            return GripCommand(self.grip, "keep")
        direction = self._direction(slip)
        if direction == "slip_up":
            return self._release()
        if direction == "slip_down":
            return self._tighten(max(self._magnitude(slip), 1.0), dt)
        return GripCommand(self.grip, "keep")


class ForceMinimisingController(_Base):
    """§3.4: the least grip that holds: it lowers the grip while nothing slips, raises it on slip.

    The grip falls at ``relax_rate`` (faster than tighten-on-slip's) down to ``min_grip``; on
    slip it rises at ``gain * s`` per second and, at the onset of each slip, by a ``margin``
    step (default 0.05) so that it settles just above the slipping point instead of on it.
    """

    algorithm = FORCE_MINIMISING

    def __init__(
        self,
        parameters: Mapping[str, ParameterValue] | None = None,
        *,
        threshold: float | None = 1.0,
    ) -> None:
        super().__init__(parameters, threshold=threshold)
        self.margin = _value(self.parameters, "margin")
        self._slipping = False

    def reset(self, grip: float | None = None) -> None:
        super().reset(grip)
        self._slipping = False

    def step(self, t: float, slip: SlipInput) -> GripCommand:
        dt = self._dt(t)
        s = self._magnitude(slip)
        if s < 1.0:
            self._slipping = False
            return self._relax(dt)
        before = self.grip
        if not self._slipping:
            self.grip = min(self.max_grip, self.grip + self.margin)
        self._slipping = True
        command = self._tighten(s, dt)
        return GripCommand(command.grip, "tighten" if command.grip > before else "keep")


ControllerClass = (
    type[TightenOnSlipController]
    | type[ReleaseOnSlipUpController]
    | type[ForceMinimisingController]
)

#: slipkb's own controller algorithms by name (the catalog's builds point at these classes).
BUILTIN: dict[str, ControllerClass] = {
    cls.algorithm.name: cls
    for cls in (TightenOnSlipController, ReleaseOnSlipUpController, ForceMinimisingController)
}


def make_controller(
    controller: Controller | str,
    *,
    parameters: Mapping[str, ParameterValue] | None = None,
    threshold: float | None = 1.0,
    catalog: Catalog | None = None,
) -> GraspController:
    """Build the controller a knowledge base names.

    Args:
        controller: the KB's controller (its algorithm and ``parameters``), or the name of a
            registered controller algorithm (with its defaults).
        parameters: instead of the KB's parameters (e.g. those pushed in a decision).
        threshold: the threshold of the detector feeding it, to read a continuous signal
            (None when the detector's output is an event).
        catalog: the installed algorithms (default: the entry points).

    Raises:
        UnknownNameError: no such controller algorithm is installed (the error lists them).
        ControllerError: a parameter is unknown, of the wrong type, out of bounds, or the grip
            limits are out of order.
    """
    catalog = catalog or load_catalog()
    algorithm_name = controller if isinstance(controller, str) else controller.algorithm
    algorithm = catalog.controller(algorithm_name)
    if algorithm is None:
        raise UnknownNameError("controller algorithm", algorithm_name, catalog.controllers)
    if parameters is None and not isinstance(controller, str):
        parameters = controller.parameters
    built: GraspController = algorithm.load()(parameters, threshold=threshold)
    if not isinstance(controller, str):
        built.name = controller.name
    return built


def _value(values: Mapping[str, ParameterValue], key: str) -> float:
    value = values[key]
    assert isinstance(value, int | float)  # resolved against the schema: a number
    return float(value)
