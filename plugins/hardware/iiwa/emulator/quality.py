"""Connection quality from reply timing, as the emulated controller judges it.

KUKA does not publish how Sunrise computes ``FRIConnectionQuality``; this is an assumption to
check on hardware. Over a sliding window of the last ``window`` expected replies the monitor
takes the fraction of missing replies (none, or later than ``receiveMultiplier`` periods) and
the 95th percentile of the reply latency (controller send → reply received), relative to the
period, and maps them through the thresholds of :class:`QualityThresholds`. Until the window
is full the quality is POOR (a fresh session is MONITORING_WAIT).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from cell.plugins.hardware.iiwa.fri_schema import ConnectionQuality


@dataclass(frozen=True)
class QualityThresholds:
    """Quality rules (assumptions): EXCELLENT needs a miss rate ≤ ``excellent_miss`` and p95
    latency ≤ ``excellent_latency`` periods; GOOD ≤ ``good_miss`` and ≤ ``good_latency``
    periods; FAIR ≤ ``fair_miss``; else POOR. ``window``: replies considered."""

    window: int = 40
    excellent_miss: float = 0.025
    excellent_latency: float = 0.3
    good_miss: float = 0.10
    good_latency: float = 0.8
    fair_miss: float = 0.25


class QualityMonitor:
    """Sliding-window quality estimate; feed one :meth:`record` per expected reply."""

    def __init__(self, thresholds: QualityThresholds = QualityThresholds()) -> None:
        self.t = thresholds
        self._lat: deque[float | None] = deque(maxlen=thresholds.window)
        self.quality = ConnectionQuality.POOR

    def reset(self) -> None:
        self._lat.clear()
        self.quality = ConnectionQuality.POOR

    def record(self, latency_periods: float | None) -> ConnectionQuality:
        """Record one expected reply: its latency in periods, or None when it is missing."""
        self._lat.append(latency_periods)
        self.quality = self._evaluate()
        return self.quality

    @property
    def miss_rate(self) -> float:
        if not self._lat:
            return 1.0
        return sum(1 for x in self._lat if x is None) / len(self._lat)

    @property
    def latency_p95(self) -> float:
        got = [x for x in self._lat if x is not None]
        return float(np.percentile(got, 95)) if got else float("inf")

    def _evaluate(self) -> ConnectionQuality:
        t = self.t
        if len(self._lat) < t.window:
            return ConnectionQuality.POOR
        miss = self.miss_rate
        if miss > t.fair_miss:
            return ConnectionQuality.POOR
        p95 = self.latency_p95
        if miss <= t.excellent_miss and p95 <= t.excellent_latency:
            return ConnectionQuality.EXCELLENT
        if miss <= t.good_miss and p95 <= t.good_latency:
            return ConnectionQuality.GOOD
        return ConnectionQuality.FAIR


TOLERANT = QualityThresholds(window=40, excellent_miss=0.025, excellent_latency=0.3, good_miss=0.2,
                             good_latency=3.0, fair_miss=0.5)
"""Thresholds for emulation on a loaded, shared machine (CI, a laptop running training):
scheduler stalls of tens of ms are tolerated, 30 % loss is still below GOOD. Not Sunrise."""

SIMULATION = QualityThresholds(window=40, excellent_miss=0.025, excellent_latency=0.3, good_miss=0.45,
                               good_latency=20.0, fair_miss=0.7)
"""For end-to-end simulation runs on a heavily loaded machine: timing is barely judged (only
sustained loss above 45 % aborts). Never a statement about Sunrise."""
