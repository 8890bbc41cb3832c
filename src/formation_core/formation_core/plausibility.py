"""Is a received state physically possible now?  The check every agent and monitor applies (ROS-free).

A state that passed the message checks (finite numbers, the right frame, a stamp on the control
grid: ``formation_ros.conversions``) and came from the topic's one writer
(``formation_core.provenance``) can still be wrong in a way no format check sees:

- **stamped in the future**: more than :data:`AHEAD_S` after the step the node is at (a clock
  jump of the publisher, or a replay of another flight's later samples).  In lockstep the
  simulator publishes step ``k + 1`` only once step ``k`` was answered, so a sample one step ahead
  is the most a healthy flight sends;
- **faster than the vehicle can go**: a speed over :data:`SPEED_FACTOR` times the Table 1 command
  limit ``v_c_max``, or a turn rate over that factor times ``omega_c_max`` (the first-order
  autopilots of Eq. 1 never exceed the limits they track);
- **far from the formation**: a position more than :data:`FAR_M` from the UAV's own slot of the
  shared reference at the sample's time (a GPS glitch, a spoofed fix).

Such a sample is dropped and counted (``dropped_odom_future``, ``dropped_odom_out_of_range``
on ``/diagnostics``).  In lockstep, where a step cannot go on without the sample, the receiver
holds that UAV's last good state for the step instead, as it does for a lost delivery
(``formation_core.links``); in real time it keeps using its latest good sample.  A healthy
flight never meets these bounds, so what it computes does not change (``test_plausibility``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Collection, Mapping, Optional

import numpy as np

from formation_core.dynamics import VehicleParams
from formation_core.health import Health
from formation_core.reference import FormationReference, step_time

AHEAD_S = 1.0         #: a stamp further than this after the node's step is in the future [s]
SPEED_FACTOR = 10.0   #: a speed or turn rate over this times the command limit is not a vehicle's
FAR_M = 1000.0        #: a position further than this from the UAV's slot is not the formation's [m]

FUTURE, OUT_OF_RANGE = "future", "out_of_range"


@dataclass(frozen=True)
class Plausibility:
    """The bounds of one flight: its vehicle, its shared reference and its control period."""

    vehicle: VehicleParams
    reference: FormationReference
    dt_s: float

    @property
    def speed_limit(self) -> float:
        """The largest plausible |v| [m/s]."""
        return SPEED_FACTOR * self.vehicle.v_c_max_m_s

    @property
    def rate_limit(self) -> float:
        """The largest plausible |omega| [rad/s]."""
        return SPEED_FACTOR * self.vehicle.omega_c_max_rad_s

    @property
    def ahead_steps(self) -> int:
        """How many steps after the node's own a sample may be stamped."""
        return max(1, round(AHEAD_S / self.dt_s))

    def check(self, uav: int, k: int, state, node_k: int, far: bool = True) -> Optional[tuple[str, str]]:
        """Why UAV ``uav``'s ``state`` ``(x, y, theta, v, omega)`` of step ``k`` cannot be used by a
        node at step ``node_k``, as ``(reason, detail)``, or None when it can.  ``far=False`` skips the
        distance to the slot (a UAV out of the formation: isolated, or gone away)."""
        if k > node_k + self.ahead_steps:
            return FUTURE, (f"UAV {uav}: stamp {step_time(k, self.dt_s):.3f} s is more than {AHEAD_S:g} s after "
                            f"this node's step {step_time(node_k, self.dt_s):.3f} s")
        v, w = float(state[3]), float(state[4])
        v_lim, w_lim = self.speed_limit, self.rate_limit
        if abs(v) > v_lim:
            return OUT_OF_RANGE, f"UAV {uav}: speed {v:.6g} m/s; allowed: |v| <= {v_lim:g} m/s"
        if abs(w) > w_lim:
            return OUT_OF_RANGE, f"UAV {uav}: turn rate {w:.6g} rad/s; allowed: |omega| <= {w_lim:g} rad/s"
        if far and uav in self.reference.ids:
            ref = self.reference.sample(step_time(k, self.dt_s))
            slot = ref.centre + ref.slots[ref.row(uav)]
            gap = math.hypot(float(state[0]) - slot[0], float(state[1]) - slot[1])
            if gap > FAR_M:
                return OUT_OF_RANGE, (f"UAV {uav}: position ({float(state[0]):.1f}, {float(state[1]):.1f}) is "
                                      f"{gap:.0f} m from its slot ({slot[0]:.1f}, {slot[1]:.1f}); allowed: "
                                      f"within {FAR_M:g} m")
        return None

    def failing(self, k: int, states: Mapping[int, np.ndarray]) -> dict[int, tuple[str, str]]:
        """Every UAV of ``states`` (UAV -> state of step ``k``) whose state fails :meth:`check` for a node
        at step ``k`` (the in-process run, where nothing is in the future); one array test when none does."""
        if not states:
            return {}
        uavs = list(states)
        arr = np.array([states[u] for u in uavs], dtype=float)
        ref = self.reference.sample(step_time(k, self.dt_s))
        rows = [ref.row(u) for u in uavs]
        gap2 = ((arr[:, :2] - (ref.centre + ref.slots[rows])) ** 2).sum(axis=1)
        if (np.abs(arr[:, 3]).max() <= self.speed_limit and np.abs(arr[:, 4]).max() <= self.rate_limit
                and gap2.max() <= FAR_M * FAR_M):
            return {}
        return {u: why for u in uavs if (why := self.check(u, k, states[u], k)) is not None}


def screen_step(bounds: Plausibility, k: int, states: Mapping[int, np.ndarray], good: dict[int, np.ndarray],
                out: Collection[int] = (), failing: Optional[Mapping[int, tuple[str, str]]] = None,
                health: Optional[Health] = None, label: str = "odom") -> dict[int, np.ndarray]:
    """The in-process run's :class:`Screen`: the states of step ``k`` that a receiver uses, with those
    that fail held at ``good`` (each UAV's last good state, updated here), the UAVs ``out`` of the
    formation not checked for distance; ``failing`` is :meth:`Plausibility.failing` of ``states`` when
    known.  (A node's screen holds the last good sample *it* received; the two differ only for a UAV
    whose first sample that node ever got is implausible.)"""
    failing = bounds.failing(k, states) if failing is None else failing
    if not failing:
        good.update(states)
        return dict(states)
    out_set = set(out)
    used = {}
    for u, state in states.items():
        why = failing.get(u)
        if why is not None and u in out_set:
            why = bounds.check(u, k, state, k, far=False)
        if why is None:
            good[u] = state
            used[u] = state
            continue
        if health is not None:
            health.drop(f"{label}_{why[0]}", why[1])
        used[u] = good.get(u, state)
    return used


class Screen:
    """One receiver's screen of the states it is handed: each UAV's last good state, and the drops.

    :meth:`take` returns the state the receiver uses for the step: the sample itself when it is
    plausible; for one out of range, the UAV's last good state (held, as a lost delivery), or the
    sample as it is when the UAV has none yet; None for one stamped in the future (not this step's:
    the step's own sample comes).  Every implausible sample is counted on ``health`` as
    ``dropped_<label>_future`` or ``dropped_<label>_out_of_range``.
    """

    def __init__(self, bounds: Plausibility, health: Optional[Health] = None, label: str = "odom"):
        self.bounds, self.health, self.label = bounds, health, label
        self.good: dict[int, np.ndarray] = {}

    def take(self, uav: int, k: int, state, node_k: int, far: bool = True,
             failing: Optional[Mapping[int, tuple[str, str]]] = None):
        """``failing``: :meth:`Plausibility.failing` of the broadcast ``state`` came with, when known (one array
        test for every UAV of it, shared by the nodes of a pod): a UAV not in it needs only the stamp checked."""
        if failing is not None and uav not in failing and k <= node_k + self.bounds.ahead_steps:
            self.good[uav] = state
            return state
        why = self.bounds.check(uav, k, state, node_k, far)
        if why is None:
            self.good[uav] = state
            return state
        held = why[0] != FUTURE and uav in self.good
        if self.health is not None:
            self.health.drop(f"{self.label}_{why[0]}", why[1] + ("; its last good state is held" if held else
                                                                 "" if why[0] == FUTURE else
                                                                 "; used, for want of a good one"))
        if why[0] == FUTURE:
            return None
        return self.good[uav] if held else state
