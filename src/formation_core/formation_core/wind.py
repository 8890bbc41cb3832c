"""Wind: a constant vector plus gusts, one first-order Gauss-Markov process per axis.

The air moves over the ground with ``w(t) = w_mean + g(t)``, the same everywhere in the
formation's area (the UAVs fly a few metres apart).  ``w_mean`` has ``speed_m_s`` and blows
towards ``direction_deg`` (ENU, 0 = east, 90 = north, as ``initial.heading_deg``).  Each axis of
the gust ``g`` is a first-order Gauss-Markov process

    dg = -g / tau dt + sigma sqrt(2 / tau) dW,

stationary with variance ``sigma^2`` and correlation time ``tau``.  It is sampled exactly on the
control grid and held over each control period (as the commands are, zero-order hold):

    g_{k+1} = phi g_k + sigma sqrt(1 - phi^2) n_k,   phi = exp(-dt / tau),   n_k ~ N(0, I),

with ``g_0`` drawn from the stationary law, so the variance is ``sigma^2`` at every step.  Its
random numbers come from a generator of their own, seeded with ``[seed, WIND_STREAM]``: the
position-noise stream (seeded with ``seed`` alone) draws the same samples with or without wind.
How the wind enters Eq. 1 is in :func:`formation_core.dynamics.derivative` and docs/design.md ("Wind").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from formation_core.errors import ConfigError

#: the second word of the wind's seed sequence: a stream apart from the position noise's
WIND_STREAM = 0x57494E44  # "WIND"


@dataclass(frozen=True)
class WindConfig:
    """The wind of a scenario (key ``wind``); ``speed_m_s = gust_sigma_m_s = 0`` is still air."""

    speed_m_s: float = 0.0        #: mean wind speed [m/s]
    direction_deg: float = 0.0    #: where the mean wind blows towards, ENU [deg] (0 = east, 90 = north)
    gust_sigma_m_s: float = 0.0   #: standard deviation of the gust on each axis [m/s]
    gust_tau_s: float = 5.0       #: correlation time of the gusts [s]
    seed: Optional[int] = None    #: the wind's seed; ``None``: the scenario's noise seed (another stream)

    @property
    def enabled(self) -> bool:
        return self.speed_m_s > 0 or self.gust_sigma_m_s > 0

    def mean(self) -> np.ndarray:
        """The mean wind vector [m/s] (east, north)."""
        a = math.radians(self.direction_deg)
        return np.array([self.speed_m_s * math.cos(a), self.speed_m_s * math.sin(a)])

    def describe(self) -> str:
        if not self.enabled:
            return "none"
        return (f"{self.speed_m_s:g} m/s towards {self.direction_deg:g} deg, gusts {self.gust_sigma_m_s:g} m/s "
                f"(tau {self.gust_tau_s:g} s)")


STILL = WindConfig()


class WindField:
    """The wind on the control grid, step by step (``at(k)`` for non-decreasing ``k``)."""

    def __init__(self, config: WindConfig, seed: int, dt_s: float):
        self.config, self.dt_s = config, dt_s
        self.mean = config.mean()
        self.sigma = config.gust_sigma_m_s
        self.phi = math.exp(-dt_s / config.gust_tau_s)
        self.rng = np.random.default_rng([int(seed), WIND_STREAM]) if self.sigma > 0 else None
        self.k = 0
        self.gust = self.rng.normal(0.0, self.sigma, size=2) if self.rng is not None else np.zeros(2)

    def at(self, k: int) -> np.ndarray:
        """The wind [m/s] (east, north) held over control step ``k``."""
        if k < self.k:
            raise ValueError(f"wind of step {k} asked after step {self.k}: the field only goes forward")
        if self.rng is None:  # no gusts: the mean wind alone
            self.k = k
        while self.k < k:
            self.gust = self.phi * self.gust + self.sigma * math.sqrt(1.0 - self.phi ** 2) * self.rng.normal(size=2)
            self.k += 1
        return self.mean + self.gust


def air_displacement(before: np.ndarray, after: np.ndarray, span_s: float) -> np.ndarray:
    """How far a vehicle's air velocity ``v [cos psi, sin psi]`` carried it between two of its states
    ``span_s`` apart (the trapezoidal rule); its ground displacement minus this is the air's (Eq. 1 with
    wind: the wind adds to the ground velocity and changes no heading or speed).  The monitors' wind
    estimates use it (fdi/twin.py, fdi/conformance.py)."""
    h = 0.5 * span_s  # component by component, the arithmetic of the (2,) arrays' to the bit, without them
    v0, psi0, v1, psi1 = float(before[3]), float(before[2]), float(after[3]), float(after[2])
    return np.array((h * (v0 * math.cos(psi0) + v1 * math.cos(psi1)), h * (v0 * math.sin(psi0) + v1 * math.sin(psi1))))


def field(config: WindConfig, noise_seed: int, dt_s: float) -> Optional[WindField]:
    """The :class:`WindField` of ``config`` (``None`` for still air: Eq. 1 exactly as without wind)."""
    if not config.enabled:
        return None
    return WindField(config, noise_seed if config.seed is None else config.seed, dt_s)


def parse_spec(text: str, key: str = "--wind") -> WindConfig:
    """``SPEED[,DIRECTION_DEG[,GUST_SIGMA[,GUST_TAU_S]]]`` or ``none``; raises ConfigError naming ``key``."""
    allowed = ("SPEED[,DIRECTION_DEG[,GUST_SIGMA[,GUST_TAU_S]]] in m/s, deg, m/s, s (e.g. 2,45,0.5,5), "
               "or none")
    if text.strip().lower() in ("none", "0"):
        return STILL
    try:
        nums = [float(x) for x in text.split(",")]
    except ValueError:
        nums = []
    if not 1 <= len(nums) <= 4 or not all(math.isfinite(x) for x in nums):
        raise ConfigError(f"{key}: got {text!r}; allowed: {allowed}")
    names = ("speed_m_s", "direction_deg", "gust_sigma_m_s", "gust_tau_s")
    return check(WindConfig(**dict(zip(names, nums))), key)


#: the rule of each key: (check, allowed) -- one rule for the scenario file, the flags and the parameters
RULES = {
    "speed_m_s": (lambda x: 0 <= x <= 20, "a speed from 0 to 20 m/s"),
    "direction_deg": (lambda x: -360 <= x <= 360, "an angle from -360 to 360 deg (ENU, 0 = east, 90 = north)"),
    "gust_sigma_m_s": (lambda x: 0 <= x <= 10, "a standard deviation from 0 to 10 m/s"),
    "gust_tau_s": (lambda x: 0.1 <= x <= 3600, "a correlation time from 0.1 to 3600 s"),
}


def check(config: WindConfig, key: str) -> WindConfig:
    """``config`` with every value within its rule; else ConfigError ``KEY.NAME: got V; allowed: ...``."""
    for name, (ok, allowed) in RULES.items():
        v = getattr(config, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not ok(v):
            raise ConfigError(f"{key}.{name}: got {v!r}; allowed: {allowed}")
    return config
