"""A monitor's running estimate of the position noise it observes, and the floor it sets (ROS-free).

The thresholds are calibrated for a named position noise (``floor_m`` = :data:`FLOOR_SIGMAS`
times its sigma, docs/design.md section 2).  A monitor measures the noise it really sees from its
residual vectors ``e_u = r_f(observed u) - r_f(predicted u)`` (the ``paper`` method, without a
prediction: the observed output points themselves).  The second difference over three steps,
``e_k - 2 e_{k-1} + e_{k-2}``, removes what the motion and a slowly growing failure contribute
(at most ``a dt^2``, 2.5 cm at the vehicle's largest acceleration) and leaves
``6 sigma^2`` per axis of white position noise, so ``sigma^2 ~ mean |d2 e|^2 / 12`` over every
UAV observed and the last :data:`WINDOW_STEPS` steps.  A restart of the prediction breaks the
differences; they start again after it.

The floor then follows the noise: :data:`FLOOR_SIGMAS` times the estimate, never under
:data:`MIN_FLOOR_M`, and the calibrated floor until the window is full.  An estimate over
:data:`WARN_RATIO` times the calibrated sigma is reported (``/diagnostics``, the summary).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Mapping, Optional

import numpy as np

FLOOR_SIGMAS = 3.0   #: the floor is this many sigmas of the noise (0.3 m for the calibrated 0.1 m)
MIN_FLOOR_M = 0.05   #: the floor never goes under this [m] (rounding and the model's own errors)
WINDOW_STEPS = 100   #: steps averaged (5 s at 20 Hz)
WARN_RATIO = 1.5     #: an estimate over this times the calibrated sigma is reported


class NoiseEstimate:
    """The running noise estimate of one monitor (time passed in as step indices, never read)."""

    def __init__(self, calibrated_sigma_m: float, window_steps: int = WINDOW_STEPS):
        self.calibrated_sigma_m = float(calibrated_sigma_m)
        self._window: deque[float] = deque(maxlen=window_steps)
        self._last: dict[int, tuple[int, tuple[float, float]]] = {}
        self._before: dict[int, tuple[int, tuple[float, float]]] = {}

    def restart(self) -> None:
        """The prediction restarted: the differences start again (the window is kept)."""
        self._last.clear()
        self._before.clear()

    def update(self, k: int, vectors: Mapping[int, np.ndarray]) -> None:
        """Take in the residual vectors of step ``k`` (UAV -> (2,) [m], an array or two floats)."""
        sq = []
        for u, e in vectors.items():
            e = (float(e[0]), float(e[1]))  # as floats: the arithmetic of (2,) arrays, to the bit, without them
            last, before = self._last.get(u), self._before.get(u)
            if last is not None and before is not None and last[0] == k - 1 and before[0] == k - 2:
                (lx, ly), (bx, by) = last[1], before[1]
                dx, dy = e[0] - 2.0 * lx + bx, e[1] - 2.0 * ly + by
                sq.append(dx * dx + dy * dy)
            if last is not None:
                self._before[u] = last
            self._last[u] = (k, e)
        if sq:
            self._window.append(sum(sq) / (12.0 * len(sq)))

    @property
    def ready(self) -> bool:
        """True once the window is full."""
        return len(self._window) == self._window.maxlen

    @property
    def sigma_m(self) -> Optional[float]:
        """The estimated sigma [m] of the position noise, None before any difference."""
        if not self._window:
            return None
        return math.sqrt(sum(self._window) / len(self._window))

    def floor_m(self, calibrated_floor_m: float) -> float:
        """The floor the thresholds use now [m]."""
        sigma = self.sigma_m
        if not self.ready or sigma is None:
            return calibrated_floor_m
        return max(MIN_FLOOR_M, FLOOR_SIGMAS * sigma)

    @property
    def exceeded(self) -> bool:
        """True when the noise observed is over :data:`WARN_RATIO` times what the thresholds assume."""
        sigma = self.sigma_m
        return self.ready and sigma is not None and sigma > WARN_RATIO * self.calibrated_sigma_m
