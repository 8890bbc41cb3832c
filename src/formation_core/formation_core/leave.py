"""A graceful leave: a UAV announces that it leaves the formation, and flies away (ROS-free).

Timing (docs/design.md, "Communication faults and leaving"): UAV ``j``'s monitor announces the
leave at the first step ``L`` with ``t_L >= time_s`` (its index array of step ``L`` says
``leaving``, and it publishes a ``formation_msgs/LeaveNotice``).  Every monitor, ``j``'s included,
removes ``j`` at step ``L + 1``, when it reads the index arrays of step ``L``: Eq. 32 rewires the
graph as for an isolation, but no failure is reported and the summary counts no alarm.  The other
agents adopt the new graph from step ``L + 2``, as after an isolation.  ``j``'s agent reads the same
index array of its monitor and, from step ``L + 1``, flies away: :func:`departure_command`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from formation_core.dynamics import VehicleParams, saturate

#: heading-rate gain of the departure [1/s]
DEPARTURE_TURN_GAIN = 2.0


@dataclass(frozen=True)
class Leave:
    """UAV ``uav`` leaves the formation at ``time_s`` (sim time)."""

    uav: int
    time_s: float


def departure_command(state: np.ndarray, centre: np.ndarray, vehicle: VehicleParams) -> np.ndarray:
    """``(v_c, omega_c)`` of a leaving UAV: full speed (Table 1's limit), turning to head straight
    away from the formation's reference centre ``centre`` (so it opens its distance to every slot)."""
    away = np.asarray(state[:2], dtype=float) - np.asarray(centre, dtype=float)
    psi = float(state[2])
    want = math.atan2(away[1], away[0]) if np.hypot(*away) > 1e-9 else psi
    err = (want - psi + math.pi) % (2 * math.pi) - math.pi
    return saturate(np.array([vehicle.v_c_max_m_s, DEPARTURE_TURN_GAIN * err]), vehicle)
