"""Device time to host time, and 32-bit device stamps to 64-bit device time.

The firmware stamps samples with its own microsecond clock (a 16 MHz resonator: up to
0.5 % off, so hundreds of microseconds per second of drift against the PC). Recordings
keep device time, because valve pulses and samples are timed on it; the host clock is
only needed to plan when pulses start and to relate a recording to wall time.

Each heartbeat is a sync point: the host notes when it sent the request and when the
answer came; the device time in the answer was read somewhere in between. The
midpoint has an error of at most half the round trip, so the map is fitted to the
points with the shortest round trips (offset and rate, least squares).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

WRAP = 1 << 32


def unwrap_us(t32: int, reference_us: int) -> int:
    """The 64-bit device time nearest `reference_us` whose low 32 bits are `t32`."""
    delta = ((t32 - reference_us) + (1 << 31)) % WRAP - (1 << 31)
    return reference_us + delta


@dataclass
class ClockMap:
    """host_ns = offset_ns + rate * device_us * 1000, fitted to recent sync points."""

    keep: int = 64
    _points: deque[tuple[int, int, int]] = field(default_factory=deque)  # rtt, device_us, host_ns
    offset_ns: float = 0.0
    rate: float = 1.0
    best_rtt_ns: int = 0

    def add(self, host_sent_ns: int, host_received_ns: int, device_us: int) -> None:
        rtt = host_received_ns - host_sent_ns
        self._points.append((rtt, device_us, (host_sent_ns + host_received_ns) // 2))
        while len(self._points) > self.keep:
            self._points.popleft()
        self._fit()

    @property
    def synced(self) -> bool:
        return bool(self._points)

    @property
    def sync_points(self) -> int:
        return len(self._points)

    def _fit(self) -> None:
        pts = sorted(self._points)[: max(2, len(self._points) // 2)]  # the quickest half
        self.best_rtt_ns = pts[0][0]
        if len(pts) < 2 or max(p[1] for p in pts) - min(p[1] for p in pts) < 1_000_000:
            _, d, h = pts[0]
            self.rate, self.offset_ns = 1.0, h - d * 1000.0
            return
        n = len(pts)
        mx = sum(p[1] for p in pts) / n
        my = sum(p[2] for p in pts) / n
        sxx = sum((p[1] - mx) ** 2 for p in pts)
        sxy = sum((p[1] - mx) * (p[2] - my) for p in pts)
        slope_ns_per_us = sxy / sxx
        # A real resonator is within 0.5 %; a wilder fit means too few or noisy points.
        if abs(slope_ns_per_us / 1000.0 - 1.0) > 0.01:
            slope_ns_per_us = 1000.0
        self.rate = slope_ns_per_us / 1000.0
        self.offset_ns = my - slope_ns_per_us * mx

    def to_host_ns(self, device_us: int) -> int:
        return round(self.offset_ns + self.rate * device_us * 1000.0)

    def to_device_us(self, host_ns: int) -> int:
        return round((host_ns - self.offset_ns) / (self.rate * 1000.0))

    def to_dict(self) -> dict[str, float]:
        return {
            "offset_ns": self.offset_ns,
            "rate": self.rate,
            "best_round_trip_us": self.best_rtt_ns / 1000.0,
            "sync_points": self.sync_points,
        }
