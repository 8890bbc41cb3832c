"""The monitor's prediction of the healthy formation (the residual method)."""

import math

import numpy as np
import pytest

from formation_core.consensus import AgentCore, Gains
from formation_core.dynamics import Failure, VehicleParams, World, initial_states
from formation_core.fdi.twin import FormationTwin, TwinPool
from formation_core.linearisation import output_point
from formation_core.reference import FormationReference, Turn, step_time

pytestmark = pytest.mark.unit
SLOTS = {1: (0.0, 6.0), 2: (-6.0, 0.0), 3: (6.0, 0.0)}
RF = {1: [2, 3], 2: [1], 3: [1]}
REF = FormationReference(SLOTS, [Turn(3.0, math.pi / 2, 0.3)], 2.0)
G, V, DT = Gains(), VehicleParams(), 0.05


def fly(failures, steps=300):
    ids = [1, 2, 3]
    pts = np.array([SLOTS[u] for u in ids])
    world = World(ids, initial_states(ids, pts, math.pi / 2, 2.0, V.d_m), V, failures)
    agents = {u: AgentCore(u, RF[u], REF, G, V) for u in ids}
    twin = FormationTwin(REF, G, V, DT, 4)
    twin.reset(0.0, world.state_map(), RF)
    worst = np.zeros((steps, 3))
    for k in range(steps):
        t = step_time(k, DT)
        twin.advance_to(t)
        obs = world.state_map()
        worst[k] = [np.linalg.norm(output_point(obs[u], V.d_m)[0] - twin.output_points()[u]) for u in ids]
        world.step(t, np.array([agents[u].command(t, obs) for u in ids]), DT, 4)
    return worst


def test_a_healthy_formation_follows_its_prediction_through_a_turn_to_rounding():
    assert fly([]).max() < 1e-9


def test_a_stopped_uav_departs_from_its_prediction_at_once():
    res = fly([Failure(2, 4.0, "stop")])
    k_fail = int(4.0 / DT)
    assert res[:k_fail].max() < 1e-9
    assert res[k_fail + 40, 1] > 1.0  # 2 s after the failure, more than a metre off
    assert res[k_fail + 40, 1] > 2 * max(res[k_fail + 40, 0], res[k_fail + 40, 2])  # more than those it drags


def test_a_pool_builds_one_twin_per_reset():
    pool = TwinPool(REF, G, V, DT, 4)
    states = {u: np.array([*SLOTS[u], math.pi / 2, 2.0, 0.0]) for u in SLOTS}
    assert pool.get(0.0, states, RF) is pool.get(0.0, states, RF)
    assert pool.get(1.0, states, RF) is not pool.get(0.0, states, RF)


# a chain 2 <- 1 <- 3 <- 4 (rows are receivers): monitor 4's local twin predicts 3 and 4; 1, which 3 reads, is
# its boundary, taken from the observations at every step
SLOTS4 = {1: (0.0, 6.0), 2: (-6.0, 0.0), 3: (6.0, 0.0), 4: (12.0, -6.0)}
RF4 = {1: [2, 3], 2: [1], 3: [1], 4: [3]}
REF4 = FormationReference(SLOTS4, [Turn(3.0, math.pi / 2, 0.3)], 2.0)


def fly4(failures, members, steps=300):
    """Every step, the distance of each UAV's observed output point from the twin's prediction (NaN: not
    predicted); the twin of ``members`` (None: the whole formation)."""
    ids = [1, 2, 3, 4]
    pts = np.array([SLOTS4[u] for u in ids])
    world = World(ids, initial_states(ids, pts, math.pi / 2, 2.0, V.d_m), V, failures)
    agents = {u: AgentCore(u, RF4[u], REF4, G, V) for u in ids}
    twin = FormationTwin(REF4, G, V, DT, 4)
    twin.reset(0.0, world.state_map(), RF4, members=members)
    off = np.full((steps, 4), np.nan)
    for k in range(steps):
        t = step_time(k, DT)
        obs = world.state_map()
        twin.advance_to(t, obs)
        for n, u in enumerate(ids):
            if u in twin.order:
                off[k, n] = np.linalg.norm(output_point(obs[u], V.d_m)[0] - twin.output_points()[u])
        world.step(t, np.array([agents[u].command(t, obs) for u in ids]), DT, 4)
    return off


def test_a_local_twin_predicts_only_its_members_and_reads_its_boundary_from_the_observations():
    twin = FormationTwin(REF4, G, V, DT, 4)
    states = {u: np.array([*SLOTS4[u], math.pi / 2, 2.0, 0.0]) for u in SLOTS4}
    twin.reset(0.0, states, RF4, members=(3, 4))
    assert twin.order == (3, 4) and twin.boundary == (1,) and twin.lap.shape == (2, 3)
    assert set(twin.output_points()) == {3, 4}
    # healthy, through the turn: its members follow their prediction to rounding, as the whole formation's twin
    assert np.nanmax(fly4([], (3, 4))) < 1e-9


def test_a_failure_on_the_boundary_is_followed_a_failed_member_departs_at_once():
    k_fail = int(4.0 / DT)
    boundary = fly4([Failure(1, 4.0, "stop")], (3, 4))
    whole = fly4([Failure(1, 4.0, "stop")], None)
    # UAV 3 is dragged by the stopped UAV 1: the formation's twin sees it depart, the local one reads 1 as it is
    assert whole[k_fail + 40, 2] > 0.3
    assert np.nanmax(boundary[:, 2:]) < 1e-9
    member = fly4([Failure(3, 4.0, "stop")], (3, 4))
    assert member[:k_fail, 2:].max() < 1e-9
    assert member[k_fail + 1, 2] > 1e-4  # at once
    assert member[k_fail + 40, 2] > 0.3 and member[k_fail + 40, 2] > 3 * member[k_fail + 40, 3]  # more than 4


def test_a_pool_makes_each_monitor_its_own_local_twin_and_shares_the_whole_formation_s():
    pool = TwinPool(REF4, G, V, DT, 4)
    states = {u: np.array([*SLOTS4[u], math.pi / 2, 2.0, 0.0]) for u in SLOTS4}
    local = pool.get(0.0, states, RF4, members=(3, 4))
    # its boundary and its wind come from what its monitor sees: never another monitor's
    again = pool.get(0.0, states, RF4, members=(4, 3))
    assert again is not local and again.order == local.order == (3, 4)
    assert pool.get(0.0, states, RF4) is pool.get(0.0, states, RF4)
    assert pool.get(0.0, states, RF4, members=(1, 2)).order == (1, 2)


def test_a_local_twin_leaves_out_a_uav_removed_from_the_graph_and_says_what_it_never_saw():
    twin = FormationTwin(REF4, G, V, DT, 4)
    states = {u: np.array([*SLOTS4[u], math.pi / 2, 2.0, 0.0]) for u in SLOTS4}
    # UAV 1 removed, but UAV 3's row as a peer reported it still names it
    rows = {2: [], 3: [1], 4: [3]}
    twin.reset(0.0, states, rows, members=(3, 4))
    assert twin.rows == {3: (), 4: (3,)} and twin.boundary == () and twin.unseen == ()
    assert twin.rows_of({2: [], 3: [2], 4: [3]}) != twin.rows  # a rewired member: its monitor restarts the twin
    twin.reset(0.0, {u: x for u, x in states.items() if u != 1}, RF4, members=(3, 4))
    assert twin.unseen == (1,) and twin.boundary == ()  # never observed: out of the law, and listed
