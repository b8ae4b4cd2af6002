"""Errors of the detector side (signals, recordings, the motion monitor).

::

    DetectorsError
    ├── SignalError       an array of the wrong shape, or with NaN/infinite readings
    └── RecordingError    a bag that cannot be read as asked (file, topic, message index)
        └── LabelError    a ground-truth label that names no known action
"""

from __future__ import annotations


class DetectorsError(Exception):
    """Base of every error the detector side raises on purpose."""


class SignalError(DetectorsError, ValueError):
    """Input arrays that the detectors cannot use: says which array, its shape, what is valid."""


class RecordingError(DetectorsError):
    """A recording problem, located by file, topic and message index where known."""

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        topic: str | None = None,
        index: int | None = None,
    ) -> None:
        self.file = file
        self.topic = topic
        self.index = index
        where = ", ".join(
            part
            for part in (
                file,
                f"topic {topic}" if topic else None,
                f"message {index}" if index is not None else None,
            )
            if part
        )
        super().__init__(f"{where}: {message}" if where else message)


class LabelError(RecordingError):
    """A label on the ground-truth topic that names no known action."""
