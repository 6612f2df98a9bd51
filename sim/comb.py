"""The weeding mechanism: a servo that spreads two comb plates (sec. 2.1.1, Figure 4).

The comb sits ``sensor_to_comb_mm`` (100 mm) after the sensors. Its plates need ``open_ms`` to
spread fully and ``close_ms`` to close; the command reaches the servo ``latency_ms`` after the
PLC wrote it (RS485). Its teeth reach ``zone_half_mm`` along the row on either side of the comb
line: a plant passes safely only if the comb is fully open while its stem is inside that zone;
a weed is weeded if the comb is at most half open when it reaches the comb line.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

__all__ = ["CombSpec", "ServoComb"]


@dataclass(frozen=True)
class CombSpec:
    sensor_to_comb_mm: float = 100.0
    open_ms: float = 60.0
    close_ms: float = 60.0
    latency_ms: float = 2.0
    zone_half_mm: float = 10.0


class ServoComb:
    """Comb opening 0 (closed) .. 1 (fully open) as a piecewise-linear function of time."""

    def __init__(self, spec: CombSpec = CombSpec()) -> None:
        self.spec = spec
        self._t = [float("-inf")]   # segment start times
        self._p = [0.0]             # opening at the segment start
        self._dir = [-1]            # +1 opening, -1 closing
        self.command = False
        self.commands = 0           # number of open commands

    def _pos_in(self, i: int, t: float) -> float:
        rate = 1.0 / self.spec.open_ms if self._dir[i] > 0 else 1.0 / self.spec.close_ms
        if self._t[i] == float("-inf"):
            return self._p[i]
        p = self._p[i] + self._dir[i] * rate * (t - self._t[i])
        return min(1.0, max(0.0, p))

    def position(self, t_ms: float) -> float:
        i = bisect.bisect_right(self._t, t_ms) - 1
        return self._pos_in(max(i, 0), t_ms)

    def set_command(self, open_: bool, t_ms: float) -> None:
        """The PLC's command at ``t_ms``; it acts ``latency_ms`` later."""
        if open_ == self.command:
            return
        self.command = open_
        if open_:
            self.commands += 1
        t = t_ms + self.spec.latency_ms
        p = self.position(t)
        self._t.append(t)
        self._p.append(p)
        self._dir.append(1 if open_ else -1)

    def fully_open_during(self, t0: float, t1: float, step_ms: float = 0.5) -> bool:
        t = t0
        while t <= t1:
            if self.position(t) < 1.0:
                return False
            t += step_ms
        return self.position(t1) >= 1.0

    def min_opening_during(self, t0: float, t1: float, step_ms: float = 0.5) -> float:
        m, t = 1.0, t0
        while t <= t1:
            m = min(m, self.position(t))
            t += step_ms
        return min(m, self.position(t1))
