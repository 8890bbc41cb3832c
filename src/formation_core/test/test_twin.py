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


def fly_late(told: bool, steps=200, late_every=5):
    """UAV 2's agent is late every ``late_every`` steps of the turn: it flies its command of the step before over
    that period (real time's zero-order hold); the twin is ``told`` the step of the command each UAV flew."""
    ids = [1, 2, 3]
    pts = np.array([SLOTS[u] for u in ids])
    world = World(ids, initial_states(ids, pts, math.pi / 2, 2.0, V.d_m), V, [])
    agents = {u: AgentCore(u, RF[u], REF, G, V) for u in ids}
    twin = FormationTwin(REF, G, V, DT, 4)
    twin.reset(0.0, world.state_map(), RF)
    last = None
    flown = None
    worst = 0.0
    for k in range(steps):
        t = step_time(k, DT)
        twin.advance_to(t, world.state_map(), flown if told else None)
        obs = world.state_map()
        worst = max(worst, max(np.linalg.norm(output_point(obs[u], V.d_m)[0] - twin.output_points()[u]) for u in ids))
        u = np.array([agents[i].command(t, obs) for i in ids])
        computed = u.copy()
        late = last is not None and k >= 60 and k % late_every == 0
        flown = {1: k, 2: k - 1 if late else k, 3: k}
        if late:
            u[1] = last[1]
        world.step(t, u, DT, 4)
        last = computed
    return worst


def test_a_late_command_the_twin_is_told_of_is_predicted_and_one_it_is_not_shows_in_the_residual():
    # real time: a late command leaves the one before it in force; the broadcast says which step's each UAV flew
    assert fly_late(told=True) < 1e-9
    assert fly_late(told=False) > 1e-4


def test_a_command_flown_as_computed_changes_nothing():
    # the lockstep case: every UAV flew its command of the step before, the twin is the same as untold
    assert fly_late(told=True, late_every=10**9) == fly_late(told=False, late_every=10**9)


def test_a_residual_monitor_told_of_a_late_command_keeps_that_uav_s_residual_at_zero():
    """The paper scenario without noise, the residual index: UAV 3's agent is late every fourth step of the first
    turn (55 s on) and flies its command of the step before.  Its monitor, given the step of the command each UAV
    flew (the broadcast's command_stamp_s), predicts that; not given it, the lag shows in UAV 3's residual."""
    from dataclasses import replace

    from formation_core import batch
    from formation_core import scenario as S
    from formation_core.fdi.monitor import MonitorCore

    sc = S.load("paper").with_overrides(noise_sigma_m=0.0)
    sc = replace(sc, fdi=replace(sc.fdi, method="residual"), failures=())
    ref = sc.reference()

    def worst_residual_of_3(told: bool) -> float:
        world = World(sc.ids, sc.initial_states(), sc.vehicle, [])
        agents = batch.make_agents(sc)
        mon = MonitorCore(3, sc.receive_from, ref, sc.fdi, sc.vehicle, sc.gains, sc.dt_s, sc.substeps)
        shared: dict = {}
        flown, last, worst = None, None, 0.0
        for k in range(int(62.0 / sc.dt_s)):
            t = step_time(k, sc.dt_s)
            obs = world.state_map()
            out = mon.step(t, obs, shared, flown=flown if told else None)
            shared = {3: (out.epoch, out.entries, out.row, out.removed)}
            if k * sc.dt_s >= 55.0:
                worst = max(worst, max(e.value_m for e in out.entries if e.members == (3,)))
            u = np.array([agents[i].command(t, obs) for i in sc.ids])
            computed = u.copy()
            late = last is not None and k * sc.dt_s >= 55.0 and k % 4 == 0
            flown = {i: k for i in sc.ids}
            if late:
                u[sc.ids.index(3)] = last[sc.ids.index(3)]
                flown[3] = k - 1
            world.step(t, u, sc.dt_s, sc.substeps)
            last = computed
        return worst

    told, untold = worst_residual_of_3(True), worst_residual_of_3(False)
    assert told < 1e-6 < 1e-3 < untold, (told, untold)
