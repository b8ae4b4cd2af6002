"""Grasp controllers (§3.4 and §4.1 of the paper): a slip signal in, a grip command out.

Every controller is built from the knowledge base's :class:`~slipkb.ontology.model.Controller`
(its ``parameters``) and the threshold of the detector that feeds it, and exposes the same two
calls: ``reset(grip=None)`` and ``step(t, slip) -> GripCommand``. The registry
:data:`CONTROLLERS` maps the ontology individual's name to the class; callers pass a name
(:func:`make_controller`) and an unknown one raises an error that lists the registered names.

Grip is a normalised command, 0 (open) to 1 (the hand's full grip force); the gripper (real or
:mod:`.world`) turns it into a force. The input ``slip`` of one step is what the active detector
produced for that frame:

* a float: a continuous slip signal (signed for the force detector, >= 0 for the tactile one);
  its magnitude is read relative to the detector's ``threshold``: ``s = |value| / threshold``,
  and ``s >= 1`` is a slip;
* a str: a discrete event, ``"slip_up"``, ``"slip_down"`` or ``"slip"`` (direction unknown);
* ``None``: no slip (the combined detector's "n/a", or no detector output this frame).

Parameters (ontology ``slip:value`` literals; defaults in brackets):

* ``gain`` [0.5]: grip raised per second per unit of normalised slip ``s``;
* ``min_grip`` [0.2]: the floor the grip relaxes to; ``max_grip`` [1.0]: the ceiling;
* ``release_grip`` [0.0]: the grip a release commands;
* ``relax_rate`` [0.02 per s, 0.1 for force-minimising]: how fast the grip falls while there
  is no slip;
* ``max_ratio`` [4.0]: ``s`` is capped here, so one huge reading (a knock on the sensor) does
  not slam the hand shut.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal, Protocol

from slipkb.ontology.errors import ControllerError, UnknownNameError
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

    def reset(self, grip: float | None = None) -> None:
        """Start over, from ``grip`` (the hand's current command) or from ``min_grip``."""

    def step(self, t: float, slip: SlipInput) -> GripCommand:
        """Consume one detector output at time ``t`` (s) and command the grip."""



def _number(params: Mapping[str, ParameterValue], key: str, default: float) -> float:
    value = params.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ControllerError(f"controller parameter {key!r} must be a number, got {value!r}")
    return float(value)


class _Base:
    """Shared state: parameters, the current grip and the time of the last step."""

    name = ""
    default_relax_rate = 0.02

    def __init__(
        self, parameters: Mapping[str, ParameterValue] | None = None, *, threshold: float = 1.0
    ) -> None:
        params = dict(parameters or {})
        self.gain = _number(params, "gain", 0.5)
        self.min_grip = _number(params, "min_grip", 0.2)
        self.max_grip = _number(params, "max_grip", 1.0)
        self.release_grip = _number(params, "release_grip", 0.0)
        self.relax_rate = _number(params, "relax_rate", self.default_relax_rate)
        self.max_ratio = _number(params, "max_ratio", 4.0)
        if not 0.0 <= self.release_grip <= self.min_grip <= self.max_grip <= 1.0:
            raise ControllerError(
                f"{self.name}: need 0 <= release_grip <= min_grip <= max_grip <= 1, got "
                f"{self.release_grip}, {self.min_grip}, {self.max_grip}"
            )
        if threshold <= 0.0:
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
        return abs(float(slip)) / self.threshold

    def _direction(self, slip: SlipInput) -> str | None:
        """``slip_up``/``slip_down``/None; a signed signal is thresholded (§2.1's rule)."""
        if slip is None:
            return None
        if isinstance(slip, str):
            return slip if slip in ("slip_up", "slip_down") else None
        if slip >= self.threshold:
            return "slip_up"
        if slip <= -self.threshold:
            return "slip_down"
        return None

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

    name = "tighten_on_slip_controller"

    def step(self, t: float, slip: SlipInput) -> GripCommand:
        dt = self._dt(t)
        s = self._magnitude(slip)
        return self._tighten(s, dt) if s >= 1.0 else self._relax(dt)


class HandOverController(_Base):
    """Hand-over: release on ``slip_up`` (a person pulls the object), tighten on ``slip_down``.

    Needs the direction: a discrete event, or a signed signal thresholded with the detector's
    threshold. An unsigned slip (no direction) keeps the grip: releasing on it could drop the
    object. Once released the hand stays open until :meth:`reset`.
    """

    name = "hand_over_controller"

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


class PlaceController(HandOverController):
    """Place: release when the object slips up against the support surface (§4.1).

    The same reaction as the hand-over, for another cause: here the upward slip is the support
    pushing the object into the hand as the arm lowers it. Until then the grip is held where it
    is (no relaxing while the arm lowers the object); a downward slip tightens the grip (the
    object is sliding out before it touches down).
    """

    name = "place_controller"


class ForceMinimisingController(_Base):
    """§3.4: the least grip that holds: it lowers the grip while nothing slips, raises it on slip.

    The grip falls at ``relax_rate`` (faster than tighten-on-slip's) down to ``min_grip``; on
    slip it rises at ``gain * s`` per second and, at the onset of each slip, by a ``margin``
    step (default 0.05) so that it settles just above the slipping point instead of on it.
    """

    name = "force_minimising_controller"
    default_relax_rate = 0.1

    def __init__(
        self, parameters: Mapping[str, ParameterValue] | None = None, *, threshold: float = 1.0
    ) -> None:
        super().__init__(parameters, threshold=threshold)
        self.margin = _number(dict(parameters or {}), "margin", 0.05)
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
    | type[HandOverController]
    | type[PlaceController]
    | type[ForceMinimisingController]
)

#: Registry: ontology individual name -> controller class.
CONTROLLERS: dict[str, ControllerClass] = {
    "tighten_on_slip_controller": TightenOnSlipController,
    "hand_over_controller": HandOverController,
    "place_controller": PlaceController,
    "force_minimising_controller": ForceMinimisingController,
}


def make_controller(
    controller: Controller | str,
    *,
    parameters: Mapping[str, ParameterValue] | None = None,
    threshold: float = 1.0,
) -> GraspController:
    """Build the controller a knowledge base names.

    Args:
        controller: the KB's controller (its ``parameters`` are used) or a registry name.
        parameters: overrides the KB's parameters (e.g. those pushed in a decision).
        threshold: the threshold of the detector feeding it (its ``threshold``, or the
            ``force_threshold`` of the combined detector), to read a continuous signal.

    Raises:
        UnknownNameError: the name is not in :data:`CONTROLLERS` (the error lists them).
        ControllerError: a parameter is not a number or the grip limits are out of order.
    """
    name = controller if isinstance(controller, str) else controller.name
    if name not in CONTROLLERS:
        raise UnknownNameError("controller", name, CONTROLLERS)
    if parameters is None and not isinstance(controller, str):
        parameters = controller.parameters
    return CONTROLLERS[name](parameters, threshold=threshold)
