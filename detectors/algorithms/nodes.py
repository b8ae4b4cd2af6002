"""The builds of slipkb's own algorithms (declared in :mod:`.catalog`).

Each is ``build(parameters, inputs) -> SlipDetector``: ``parameters`` are the node's resolved
values (its output parameters only where it is the detector's output), ``inputs`` the upstream
node or the sensor feeding each in-port data type (see :mod:`.graph`).
"""

from __future__ import annotations

from collections.abc import Mapping

from slipkb.detectors.algorithms.combined import SlipFusion
from slipkb.detectors.algorithms.force import ForceSlipDetector
from slipkb.detectors.algorithms.frames import SlipDetector
from slipkb.detectors.algorithms.params import (
    DEFAULT_HOLD_OFF,
    ForceParameters,
    TactileParameters,
    sensor_pads,
)
from slipkb.detectors.algorithms.tactile import TactileSlipDetector
from slipkb.ontology.errors import ParameterError
from slipkb.ontology.model import ParameterValue, Sensor

Inputs = Mapping[str, "SlipDetector | Sensor"]


def force_projection(parameters: Mapping[str, ParameterValue], inputs: Inputs) -> SlipDetector:
    """eq. 1-2 on the wrench sensor's samples."""
    _sensor(inputs, "wrench", "force_projection")
    return ForceSlipDetector(ForceParameters.from_values(parameters))


def tactile_flow(parameters: Mapping[str, ParameterValue], inputs: Inputs) -> SlipDetector:
    """eq. 3-7 on the tactile sensor's pads (their layout from the knowledge base)."""
    pads = sensor_pads(_sensor(inputs, "pressure_matrix", "tactile_flow"))
    return TactileSlipDetector(TactileParameters.from_values(parameters, pads))


def slip_fusion(parameters: Mapping[str, ParameterValue], inputs: Inputs) -> SlipDetector:
    """§2.1 over the signed and the unsigned node feeding it."""
    signed = _node(inputs, "signed_slip_signal", "slip_fusion")
    unsigned = _node(inputs, "unsigned_slip_signal", "slip_fusion")
    hold_off = parameters.get("hold_off", DEFAULT_HOLD_OFF)
    return SlipFusion(
        signed,
        unsigned,
        force_threshold=float(parameters["force_threshold"]),  # type: ignore[arg-type]
        tactile_threshold=float(parameters["tactile_threshold"]),  # type: ignore[arg-type]
        hold_off=float(hold_off),  # type: ignore[arg-type]
    )


def _sensor(inputs: Inputs, data_type: str, algorithm: str) -> Sensor:
    found = inputs.get(data_type)
    if not isinstance(found, Sensor):
        raise ParameterError(
            f"{algorithm} reads its {data_type} from a sensor directly; connect a sensor that "
            f"provides {data_type} to its in port"
        )
    return found


def _node(inputs: Inputs, data_type: str, algorithm: str) -> SlipDetector:
    found = inputs.get(data_type)
    if found is None or isinstance(found, Sensor):
        raise ParameterError(
            f"{algorithm} needs a processing component producing {data_type} on that in port"
        )
    return found

