"""Where a worker's frames come from: the simulated world or a recording, by spec."""

from slipkb.detectors.sources.recording import RecordingSource
from slipkb.detectors.sources.spec import SOURCES, open_source

__all__ = ["SOURCES", "RecordingSource", "open_source"]
