"""slipkb's own algorithms and grasp controllers: their ports and typed parameters.

These are the declarations the knowledge base is checked against (``slipkb validate``) and
the only place a parameter's type, unit, bounds and default are written. They are registered
through the same entry points as any plugin's (``[project.entry-points."slipkb.algorithms"]``
and ``"slipkb.controllers"`` in ``pyproject.toml``), so the service reads them without
importing numpy or the detectors: ``build`` names the function a worker imports.

The paper's three detectors are graphs of three algorithms (§2.1):

* ``force_projection``: wrench -> signed slip signal (eq. 1-2, the weight tared);
* ``tactile_flow``: pressure matrices -> unsigned slip signal (eq. 3-7, across gaps);
* ``slip_fusion``: both signals -> a directional slip event (slip_up / slip_down).

A threshold turns a continuous signal into slip states where it leaves the detector, so it is
an *output* parameter of ``force_projection`` and ``tactile_flow`` and the fusion's own pair
(``force_threshold``, ``tactile_threshold``) inside the combined graph. A threshold has no
default: it belongs to the hand it was calibrated on (``slipkb calibrate``).
"""

from __future__ import annotations

from slipkb.ontology.algorithms import Algorithm, ControllerAlgorithm, ParameterSpec

_GRAPH = "slipkb.detectors.algorithms.nodes"
_CONTROLLERS = "slipkb.detectors.algorithms.controllers"

# --- shared parameters --------------------------------------------------------------------------

STALE_AFTER = ParameterSpec(
    "stale_after", "number", "a stream whose newest sample is older than this is unavailable "
    "(about 7 tactile frames at 30 Hz, 12 wrench samples at 50 Hz)",
    unit="s", default=0.25, minimum=0.0, exclusive=True,
)
HOLD_OFF = ParameterSpec(
    "hold_off", "number", "one slip is one event: a new event needs this long since the last",
    unit="s", default=0.25, minimum=0.0,
)

# --- force projection (eq. 1-2) -----------------------------------------------------------------

DIRECTION = ParameterSpec(
    "direction", "direction", "the slip axis d in the grasp frame (stored as a unit vector); "
    "a force along it is slip_up", default=(1.0, 0.0, 0.0),
)
GRASP_ROTATION = ParameterSpec(
    "grasp_rotation", "rotation", "R of eq. 1: sensor frame -> grasp frame (a rotation)",
    default=((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
)
TARE_SAMPLES = ParameterSpec(
    "tare_samples", "integer", "the weight is the mean of this many wrench samples after "
    "activation (0: no tare, eq. 1-2 literally); 25 = 0.5 s at 50 Hz",
    unit="samples", default=25, minimum=0,
)
FORCE_THRESHOLD = ParameterSpec(
    "threshold", "number", "|slip_force| at or above this is a slip (the paper: 1.5 N)",
    unit="N", minimum=0.0, exclusive=True,
)

FORCE_PROJECTION = Algorithm(
    name="force_projection",
    doc="eq. 1-2: the tared force rotated into the grasp frame, projected on the slip axis",
    inputs=("wrench",),
    output="signed_slip_signal",
    parameters=(DIRECTION, GRASP_ROTATION, TARE_SAMPLES, STALE_AFTER),
    output_parameters=(FORCE_THRESHOLD, HOLD_OFF),
    build=f"{_GRAPH}:force_projection",
)

# --- tactile flow (eq. 3-7) ---------------------------------------------------------------------

FULL_SCALE = ParameterSpec(
    "full_scale", "number", "raw readings are divided by this before eq. 3-7 (SDH-2 DSA: 12 "
    "bit)", unit="raw", default=4095.0, minimum=0.0, exclusive=True,
)
MAX_GAP_SECONDS = ParameterSpec(
    "max_gap_seconds", "number", "a tactile stream that stops for longer is stale (the flow "
    "history restarts); shorter gaps are compared across", unit="s", default=2.0,
    minimum=0.0, exclusive=True,
)
TACTILE_THRESHOLD = ParameterSpec(
    "threshold", "number", "slip_tactile (readings / full_scale) at or above this is a slip",
    unit="1", minimum=0.0, exclusive=True,
)

TACTILE_FLOW = Algorithm(
    name="tactile_flow",
    doc="eq. 3-7: pressure-weighted squared change of each pad's tactile flow, summed",
    inputs=("pressure_matrix",),
    output="unsigned_slip_signal",
    parameters=(FULL_SCALE, MAX_GAP_SECONDS, STALE_AFTER),
    output_parameters=(TACTILE_THRESHOLD, HOLD_OFF),
    build=f"{_GRAPH}:tactile_flow",
)

# --- slip fusion (§2.1, combined) ---------------------------------------------------------------

SLIP_FUSION = Algorithm(
    name="slip_fusion",
    doc="§2.1: slip_up / slip_down when both signals pass their thresholds, the sign from "
    "the signed one",
    inputs=("signed_slip_signal", "unsigned_slip_signal"),
    output="directional_slip_event",
    parameters=(
        ParameterSpec(
            "force_threshold", "number", "the signed signal's threshold", unit="N",
            minimum=0.0, exclusive=True,
        ),
        ParameterSpec(
            "tactile_threshold", "number", "the unsigned signal's threshold", unit="1",
            minimum=0.0, exclusive=True,
        ),
    ),
    output_parameters=(HOLD_OFF,),
    build=f"{_GRAPH}:slip_fusion",
)

# --- grasp controllers (§3.4, §4.1) -------------------------------------------------------------
# Grip is normalised: 0 open, 1 the hand's full grip force.

GAIN = ParameterSpec(
    "gain", "number", "grip raised per second per unit of normalised slip", unit="1/s",
    default=0.5, minimum=0.0,
)
MIN_GRIP = ParameterSpec(
    "min_grip", "number", "the floor the grip relaxes to", unit="1", default=0.2,
    minimum=0.0, maximum=1.0,
)
MAX_GRIP = ParameterSpec(
    "max_grip", "number", "the ceiling of the grip", unit="1", default=1.0, minimum=0.0,
    maximum=1.0,
)
MAX_RATIO = ParameterSpec(
    "max_ratio", "number", "the normalised slip is capped here, so one knock does not slam the "
    "hand shut", unit="1", default=4.0, minimum=0.0, exclusive=True,
)
RELEASE_GRIP = ParameterSpec(
    "release_grip", "number", "the grip a release commands", unit="1", default=0.0,
    minimum=0.0, maximum=1.0,
)


def _relax_rate(default: float) -> ParameterSpec:
    return ParameterSpec(
        "relax_rate", "number", "how fast the grip falls while nothing slips", unit="1/s",
        default=default, minimum=0.0,
    )


TIGHTEN_ON_SLIP = ControllerAlgorithm(
    name="tighten_on_slip",
    doc="pick and carry: the grip rises with the slip signal, relaxes slowly without slip",
    input="continuous_slip_signal",
    parameters=(GAIN, MIN_GRIP, MAX_GRIP, _relax_rate(0.02), MAX_RATIO),
    build=f"{_CONTROLLERS}:TightenOnSlipController",
)

FORCE_MINIMISING = ControllerAlgorithm(
    name="force_minimising",
    doc="§3.4: the least grip that holds: lowers the grip while nothing slips, raises it on slip",
    input="continuous_slip_signal",
    parameters=(
        GAIN, MIN_GRIP, MAX_GRIP, _relax_rate(0.1), MAX_RATIO,
        ParameterSpec(
            "margin", "number", "grip added at the onset of each slip, to settle above the "
            "slipping point", unit="1", default=0.05, minimum=0.0, maximum=1.0,
        ),
    ),
    build=f"{_CONTROLLERS}:ForceMinimisingController",
)

RELEASE_ON_SLIP_UP = ControllerAlgorithm(
    name="release_on_slip_up",
    doc="hand-over and place: release on slip_up (pulled, or pushed by the support), tighten "
    "on slip_down",
    input="directional_slip_signal",
    parameters=(GAIN, MIN_GRIP, MAX_GRIP, RELEASE_GRIP, MAX_RATIO),
    build=f"{_CONTROLLERS}:ReleaseOnSlipUpController",
)

ALGORITHMS = (FORCE_PROJECTION, TACTILE_FLOW, SLIP_FUSION)
CONTROLLER_ALGORITHMS = (TIGHTEN_ON_SLIP, FORCE_MINIMISING, RELEASE_ON_SLIP_UP)
