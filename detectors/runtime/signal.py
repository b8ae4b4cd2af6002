"""The active detector's output, downsampled for people watching it (``signal`` messages).

A detector answers every sensor frame (hundreds per second); the operator's page needs a
curve, not every sample. :class:`SignalSampler` keeps, per bin of ``bin_seconds``, the sample
of the largest magnitude (so a peak that crosses the threshold is never averaged away), and
hands out a :class:`~slipkb.ontology.protocol.SignalMessage` every ``every_seconds``, or
earlier when the detector or its threshold changes (one message is one detector's curve on
one scale). The cost per sample is a comparison; the detector does not wait for anything.
"""

from __future__ import annotations

import math

from slipkb.ontology.protocol import MAX_SIGNAL_POINTS, MAX_SLIP_VALUE, SignalMessage


class SignalSampler:
    """Bins a detector's samples and yields ``signal`` messages.

    Args:
        bin_seconds: one point per bin (0.05 s: 20 points a second).
        every_seconds: how often a message goes out (0.5 s: the page is half a second late
            at most, for two small messages a second).
    """

    def __init__(self, bin_seconds: float = 0.05, every_seconds: float = 0.5) -> None:
        if not (0 < bin_seconds <= every_seconds):
            raise ValueError(
                f"need 0 < bin_seconds <= every_seconds, got {bin_seconds}, {every_seconds}"
            )
        self.bin_seconds = bin_seconds
        self.every_seconds = every_seconds
        self._detector: str | None = None
        self._threshold = 1.0
        self._points: list[tuple[float, float]] = []
        self._bin: int | None = None
        self._since = 0.0

    def add(self, t: float, detector: str, value: float, threshold: float) -> SignalMessage | None:
        """One sample; returns a message when one is due (else None)."""
        out = None
        if detector != self._detector or threshold != self._threshold:
            out = self.flush()
            self._detector, self._threshold = detector, threshold
        if not math.isfinite(value) or not (threshold > 0):
            return out  # nothing a page could draw (and nothing the channel accepts)
        value = max(-MAX_SLIP_VALUE, min(MAX_SLIP_VALUE, value))
        if not self._points:
            self._since = t
        index = math.floor(t / self.bin_seconds)
        if index == self._bin and self._points:
            if abs(value) > abs(self._points[-1][1]):
                self._points[-1] = (t, value)
        else:
            self._bin = index
            self._points.append((t, value))
        if out is None and (t - self._since >= self.every_seconds
                            or len(self._points) >= MAX_SIGNAL_POINTS):
            out = self.flush()
        return out

    def flush(self) -> SignalMessage | None:
        """The points gathered so far as a message (None when there are none)."""
        if not self._points or self._detector is None:
            self._points = []
            return None
        # Rounded once per point sent, not per sample: a plot needs no more, and the message
        # stays small (t to 0.1 ms, six significant digits).
        points = [(round(t, 4), float(f"{v:.6g}")) for t, v in self._points]
        self._points, self._bin = [], None
        return SignalMessage(detector=self._detector, threshold=self._threshold, points=points,
                             t=points[-1][0])
