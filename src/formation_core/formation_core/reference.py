"""The time-varying formation reference (paper Sec. 6.1, Table 1).

Frames: world ENU (REP 103): x east, y north [m].  The formation rotates
clockwise with ``R(theta) = [[cos, sin], [-sin, cos]]``; the total rotation is
``Theta(t) = theta_1 + theta_2 + ...`` (paper-notes section 4: Table 1's
``theta_1`` is read as the total rotation).  Each turn ramps its angle at a
constant rate, so the paper's turns (pi/2 at pi/15 rad/s) last 7.5 s.

Everything is analytic in ``t``: slots ``r_iF``, their first and second
derivatives, the formation velocity ``v_F^d = V R(Theta) [0, 1]`` and its
derivative, and the formation centre ``c(t) = c0 + integral_0^t v_F^d``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping, Optional, Sequence

import numpy as np

#: the samples a reference keeps (FormationReference.sample)
SAMPLES_KEPT = 4


def step_time(k: int, dt_s: float) -> float:
    """Sim time of control step ``k`` [s], rounded to the nanosecond.

    Every participant (the in-process simulation, the twins, the nodes reading
    ``/clock`` in nanoseconds) uses this one value for step ``k``, so events at
    a boundary (a turn starting at exactly 50 s) fall on the same step everywhere.
    """
    return round(k * dt_s, 9)


def step_index(t_s: float, dt_s: float) -> int:
    """The control step whose time is ``t_s``."""
    return int(round(t_s / dt_s))


@dataclass(frozen=True)
class Turn:
    """One formation turn: ``angle_rad`` (positive = clockwise) ramped at ``rate_rad_s`` from ``start_s``."""

    start_s: float
    angle_rad: float
    rate_rad_s: float

    @property
    def duration_s(self) -> float:
        """How long the turn lasts [s]."""
        return abs(self.angle_rad) / self.rate_rad_s

    @property
    def end_s(self) -> float:
        """When the turn ends [s]."""
        return self.start_s + self.duration_s


def rotation(theta: float) -> np.ndarray:
    """Clockwise rotation ``R(theta)`` of Table 1."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, s], [-s, c]])


def rotation_d(theta: float) -> np.ndarray:
    """``dR/dtheta``."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[-s, c], [-c, -s]])


@dataclass(frozen=True)
class ReferenceSample:
    """The formation reference at one time, all in world frame."""

    t_s: float
    theta_rad: float          #: total rotation Theta(t)
    theta_rate_rad_s: float   #: Theta'(t)
    centre: np.ndarray        #: c(t) [m]
    velocity: np.ndarray      #: v_F^d(t) [m/s]
    acceleration: np.ndarray  #: d/dt v_F^d [m/s^2]
    slots: np.ndarray         #: (n, 2) r_iF(t) [m], rows in ``ids`` order
    slots_d: np.ndarray       #: (n, 2) r_iF'(t) [m/s]
    slots_dd: np.ndarray      #: (n, 2) r_iF''(t) [m/s^2]
    ids: tuple[int, ...]
    #: UAV -> its row, ``ids`` as a mapping (the reference's own, made once: a scan of 100 ids per call was 1 % of
    #: a 100-UAV simulation)
    rows: Mapping[int, int] = field(default_factory=dict, compare=False, repr=False)

    def row(self, uav: int) -> int:
        """UAV ``uav``'s row of :attr:`slots` (its desired offset from the centre [m])."""
        k = self.rows.get(uav)
        return self.ids.index(uav) if k is None else k  # (index: not a member raises its ValueError)

    def desired_output(self, uav: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired output point position, velocity, acceleration of ``uav``: ``c + r_iF`` and derivatives."""
        k = self.row(uav)
        return (self.centre + self.slots[k], self.velocity + self.slots_d[k],
                self.acceleration + self.slots_dd[k])


class FormationReference:
    """Slots ``r_iF^0`` rotated by the turn schedule, carried along ``c(t)``.

    Parameters
    ----------
    slots : mapping UAV id -> (x, y) slot at Theta = 0, relative to the formation centre [m]
    turns : turns, non-overlapping, in any order
    speed_m_s : formation speed ``V`` in ``v_F^d = V R(Theta) [0, 1]`` [m/s]
    centre0 : formation centre at t = 0 [m]
    """

    def __init__(self, slots: Mapping[int, Sequence[float]], turns: Sequence[Turn], speed_m_s: float,
                 centre0: Sequence[float] = (0.0, 0.0)):
        self.ids = tuple(sorted(int(i) for i in slots))
        self.rows = {u: k for k, u in enumerate(self.ids)}  #: UAV -> its row (ReferenceSample.rows)
        self.slots0 = np.array([np.asarray(slots[i], dtype=float) for i in self.ids]).reshape(-1, 2)
        self.turns = tuple(sorted(turns, key=lambda tr: tr.start_s))
        for a, b in zip(self.turns, self.turns[1:]):
            if b.start_s < a.end_s:
                raise ValueError(f"turns overlap: one starts at {b.start_s} s before the previous ends at "
                                 f"{a.end_s:.3f} s")
        for tr in self.turns:
            if not tr.rate_rad_s > 0:
                raise ValueError(f"turn at {tr.start_s} s: rate_rad_s must be > 0, got {tr.rate_rad_s}")
        self.speed = float(speed_m_s)
        self.centre0 = np.asarray(centre0, dtype=float)
        self._samples: dict[float, ReferenceSample] = {}  #: the last few samples, by time (sample())

    def signature(self) -> tuple:
        """A hashable value equal for two references that describe the same formation motion."""
        return (self.ids, self.slots0.tobytes(), self.turns, self.speed, self.centre0.tobytes())

    # -- rotation schedule -------------------------------------------------------
    def theta(self, t: float) -> tuple[float, float]:
        """Total rotation ``Theta(t)`` and its rate ``Theta'(t)``."""
        th, rate = 0.0, 0.0
        for tr in self.turns:
            sign = math.copysign(1.0, tr.angle_rad)
            if t <= tr.start_s:
                continue
            if t < tr.end_s:
                th += sign * tr.rate_rad_s * (t - tr.start_s)
                rate += sign * tr.rate_rad_s
            else:
                th += tr.angle_rad
        return th, rate

    def manoeuvre_time(self, t: float, settle_s: float) -> Optional[float]:
        """Seconds since the current turn started, while ``t`` is in a turn or ``settle_s`` after it; else None."""
        for tr in reversed(self.turns):
            if tr.start_s < t < tr.end_s + settle_s:
                return t - tr.start_s
        return None

    def centre(self, t: float) -> np.ndarray:
        """``c(t) = c0 + integral_0^t V [sin Theta, cos Theta] dtau``, segment by segment."""
        c = self.centre0.copy()
        v = self.speed
        t0, th0 = 0.0, 0.0
        for tr in self.turns:
            if tr.start_s >= t:
                break
            if tr.start_s > t0:  # straight segment before the turn
                c += v * (tr.start_s - t0) * np.array([math.sin(th0), math.cos(th0)])
                t0 = tr.start_s
            t_end = min(t, tr.end_s)
            w = math.copysign(tr.rate_rad_s, tr.angle_rad)
            th1 = th0 + w * (t_end - tr.start_s)
            c += (v / w) * np.array([math.cos(th0) - math.cos(th1), math.sin(th1) - math.sin(th0)])
            t0, th0 = t_end, th1
            if t_end >= t:
                return c
        if t > t0:
            c += v * (t - t0) * np.array([math.sin(th0), math.cos(th0)])
        return c

    def sample(self, t: float) -> ReferenceSample:
        """The whole reference at time ``t`` [s] (its arrays are shared: read them, never write them).  The last
        :data:`SAMPLES_KEPT` are kept: every agent and monitor of a process (:func:`interned`) asks for the same
        few times a step, the step's, and the plausibility screen's and a delayed law's around it."""
        cached = self._samples.get(t)
        if cached is None:
            if len(self._samples) >= SAMPLES_KEPT:
                del self._samples[next(iter(self._samples))]
            cached = self._samples[t] = self._sample(t)
        return cached

    def _sample(self, t: float) -> ReferenceSample:
        th, w = self.theta(t)
        r, rd = rotation(th), rotation_d(th)
        slots = self.slots0 @ r.T
        slots_d = w * (self.slots0 @ rd.T)
        slots_dd = -(w * w) * slots  # d2R/dtheta2 = -R; Theta'' = 0 between the kinks
        vel = self.speed * np.array([math.sin(th), math.cos(th)])
        acc = self.speed * w * np.array([math.cos(th), -math.sin(th)])
        centre = self.centre(t)
        for a in (slots, slots_d, slots_dd, vel, acc, centre):
            a.flags.writeable = False  # shared by every caller of this time: a write would change all their laws
        return ReferenceSample(t_s=t, theta_rad=th, theta_rate_rad_s=w, centre=centre, velocity=vel,
                               acceleration=acc, slots=slots, slots_d=slots_d, slots_dd=slots_dd, ids=self.ids,
                               rows=self.rows)


_INTERNED: dict[tuple, "FormationReference"] = {}


def interned(reference: "FormationReference") -> "FormationReference":
    """The one reference of this process equal to ``reference`` (:meth:`FormationReference.signature`): the
    nodes of a pod each declare theirs, and one shared sample of a time serves the 100 laws a pod computes on it
    (its agents' and its monitors' recomputed ones: fdi/conformance.py) instead of 100 samples.  A reference is
    never changed once made (every user only reads it): a change to an interned one would reach every node of
    the process, and its kept samples would be stale."""
    return _INTERNED.setdefault(reference.signature(), reference)
