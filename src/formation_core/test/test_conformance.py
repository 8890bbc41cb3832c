"""The conformance index: each UAV's obedience to its law, from the broadcast alone (fdi/conformance.py)."""

import math

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_core import scenario as S
from formation_core.consensus import AgentCore, Gains
from formation_core.dynamics import Failure, VehicleParams, World, initial_states
from formation_core.errors import ConfigError
from formation_core.fdi.conformance import Conformance, PredictionPool
from formation_core.reference import FormationReference, Turn, step_time
from formation_core.wind import WindConfig, air_displacement
from formation_core.wind import field as wind_field

pytestmark = pytest.mark.unit
SLOTS = {1: (0.0, 6.0), 2: (-6.0, 0.0), 3: (6.0, 0.0), 4: (0.0, -6.0)}
RF = {1: [2, 3], 2: [1], 3: [1], 4: [2, 3]}
REF = FormationReference(SLOTS, [Turn(3.0, math.pi / 2, 0.3)], 2.0)
G, V, DT, SUB = Gains(), VehicleParams(), 0.05, 4
IDS = [1, 2, 3, 4]


def fly(failures=(), steps=300, wind=None, compensate=False, window_s=2.0):
    """The residual vectors' norms (steps, 4) a monitor judging every UAV computes, noise-free."""
    pts = np.array([SLOTS[u] for u in IDS])
    world = World(IDS, initial_states(IDS, pts, math.pi / 2, 2.0, V.d_m), V, failures, wind=wind)
    agents = {u: AgentCore(u, RF[u], REF, G, V) for u in IDS}
    conf = Conformance(REF, G, V, DT, SUB, window_s, wind=compensate)
    out = np.full((steps, len(IDS)), np.nan)
    for k in range(steps):
        t = step_time(k, DT)
        obs = world.state_map()
        vec = conf.step(k, t, obs, RF, IDS)
        out[k] = [np.linalg.norm(vec[u]) if u in vec else np.nan for u in IDS]
        world.step(t, np.array([agents[u].command(t, obs) for u in IDS]), DT, SUB)
    return out


def test_a_healthy_formation_obeys_its_law_through_a_turn_to_rounding():
    assert np.nanmax(fly()) < 1e-9


def test_a_stopped_uav_disobeys_at_once_and_the_uavs_it_drags_do_not():
    res = fly([Failure(1, 6.0, "stop")])
    k = int(6.0 / DT)
    assert np.nanmax(res[:k + 1]) < 1e-9
    assert res[k + 10, 0] > 0.5  # half a second on, half a metre off what its agent asked
    assert np.nanmax(res[k:, 1:]) < 1e-9  # 2, 3 and 4 are dragged, and obey their law on 1's true state


def fly_delayed(delay: int, known: int, steps=200):
    """As :func:`fly`, healthy, the agents commanding on their neighbours' states of ``delay`` steps ago (the
    link model of formation_core.links, no loss), the monitor knowing a delay of ``known`` steps."""
    pts = np.array([SLOTS[u] for u in IDS])
    world = World(IDS, initial_states(IDS, pts, math.pi / 2, 2.0, V.d_m), V)
    agents = {u: AgentCore(u, RF[u], REF, G, V) for u in IDS}
    conf = Conformance(REF, G, V, DT, SUB, 2.0, delay_steps=known)
    history, out = [], np.full((steps, len(IDS)), np.nan)
    for k in range(steps):
        t = step_time(k, DT)
        history.append(world.state_map())
        m = max(k - delay, 0)
        cmds = []
        for u in IDS:
            seen = {j: (history[k] if j == u else history[m])[j] for j in agents[u].needed()}
            cmds.append(agents[u].command(t, seen, {j: step_time(m, DT) for j in RF[u]}))
        vec = conf.step(k, t, history[k], RF, IDS)
        out[k] = [np.linalg.norm(vec[u]) if u in vec else np.nan for u in IDS]
        world.step(t, np.array(cmds), DT, SUB)
    return out


def test_with_delayed_links_the_agents_obey_the_law_on_the_broadcast_of_then_when_the_delay_is_known():
    assert np.nanmax(fly_delayed(3, known=3)) < 1e-9
    assert np.nanmax(fly_delayed(3, known=0)) > 0.01  # unknown, the recomputed commands are not theirs


@pytest.mark.parametrize("kind", ["degraded", "drift", "freeze"])
def test_every_actuator_failure_disobeys(kind):
    res = fly([Failure(2, 2.0, kind)], steps=200)  # a turn starts at 3 s: a frozen command shows there
    assert np.nanmax(res[:41, 1]) < 1e-9
    assert np.nanmax(res[41:, 1]) > 0.1
    assert np.nanmax(res[:, [0, 2, 3]]) < 1e-9


def test_wind_is_left_out_only_with_the_compensation():
    def wind():
        return wind_field(WindConfig(speed_m_s=2.0, direction_deg=45.0, gust_sigma_m_s=0.5, gust_tau_s=5.0), 3, DT)
    assert np.nanmin(fly(wind=wind())[60:]) > 2.0  # the still-air prediction is off by the air's 2 s of travel
    assert np.nanmax(fly(wind=wind(), compensate=True)) < 1e-3  # the trapezoid rule's error, millimetres


finite = st.floats(-1e3, 1e3, allow_nan=False)


@given(before=st.lists(finite, min_size=5, max_size=5), after=st.lists(finite, min_size=5, max_size=5),
       span=st.floats(0.0, 10.0))
def test_the_air_velocity_displacement_is_the_trapezoid_of_the_two_velocity_vectors_to_the_bit(before, after, span):
    b, a = np.array(before), np.array(after)
    textbook = 0.5 * span * (b[3] * np.array([math.cos(b[2]), math.sin(b[2])])
                             + a[3] * np.array([math.cos(a[2]), math.sin(a[2])]))
    assert np.array_equal(air_displacement(b, a, span), textbook)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), gaps=st.sets(st.integers(1, 58), max_size=8))
def test_the_air_s_displacement_is_the_median_over_the_uavs_of_fix_minus_air_velocity_displacement(seed, gaps):
    """The wind estimate (one median a step, shared by the step's predictions) is, for every start the monitor
    holds, the component-wise median over the UAVs whose fixes hold that start, written out UAV by UAV; broadcasts
    missed (``gaps``) leave holes in the fixes."""
    conf = Conformance(REF, G, V, DT, SUB, 2.0, wind=True)
    rng = np.random.default_rng(seed)
    states = {u: np.array([*SLOTS[u], math.pi / 2, 2.0, 0.0]) for u in IDS}
    for k in range(60):
        for u in IDS:
            states[u] = states[u] + rng.normal(0.0, 0.05, 5) + np.array([0.07, 0.1, 0.0, 0.0, 0.0])
        if k not in gaps:
            conf._take_fixes(k, {u: s for u, s in states.items() if rng.random() > 0.1})
    k = max(r[-1][0] for r in conf._fixes.values())
    air = conf._air(k)
    for start in range(k - conf.window - 1, k + 1):
        rings = [{m: (p, a) for m, p, a in r} for r in conf._fixes.values() if r and r[-1][0] == k]
        moves = [(r[k][0][:2] - r[start][0][:2]) - (r[k][1] - r[start][1]) for r in rings if start in r]
        expected = np.median(np.array(moves), axis=0) if moves else np.zeros(2)
        assert np.array_equal(air(start), expected)
        assert air(start) is air(start)  # made once


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), judged=st.sampled_from(IDS))
def test_a_uavs_residual_needs_only_itself_and_its_receive_from_set(seed, judged):
    """Moving any UAV outside ``{j} U N_j`` changes nothing of ``j``'s residual (2-hop information)."""
    rng = np.random.default_rng(seed)
    base = {u: np.array([*SLOTS[u], math.pi / 2, 2.0, 0.0]) + rng.normal(0, 0.3, 5) for u in IDS}
    far = [u for u in IDS if u != judged and u not in RF[judged]]
    runs = []
    for moved in (False, True):
        conf = Conformance(REF, G, V, DT, SUB, 1.0)
        vec = None
        for k in range(25):
            states = {u: s + k * DT * np.array([0, 2.0, 0, 0, 0]) for u, s in base.items()}
            if moved:
                for u in far:
                    states[u] = states[u] + rng.normal(0, 5.0, 5)
            vec = conf.step(k, step_time(k, DT), states, RF, [judged])
        runs.append(vec[judged])
    np.testing.assert_array_equal(runs[0], runs[1])


def test_monitors_sharing_a_pool_compute_what_each_computes_alone():
    states = [{u: np.array([*SLOTS[u], math.pi / 2, 2.0, 0.0]) + 0.01 * k * np.arange(5) for u in IDS}
              for k in range(30)]
    shared = PredictionPool()
    pairs = [(Conformance(REF, G, V, DT, SUB, 0.5, pool=shared), Conformance(REF, G, V, DT, SUB, 0.5)) for _ in (0, 1)]
    judged = [[1, 2, 3], [2, 4]]
    for k, s in enumerate(states):
        for (a, b), j in zip(pairs, judged):
            va, vb = a.step(k, step_time(k, DT), s, RF, j), b.step(k, step_time(k, DT), s, RF, j)
            assert va.keys() == vb.keys()
            for u in va:
                np.testing.assert_array_equal(va[u], vb[u])


@pytest.mark.parametrize("key, value, words", [("window_s", 0, "a time in (0, 60]"),
                                               ("smooth_s", -1, "a time in [0, 60]"),
                                               ("bridge_s", 5.0, "a time in [0, fdi.buffer_s)")])
def test_a_bad_conformance_key_is_named(key, value, words):
    doc = yaml.safe_load(S.resolve("paper").read_text())
    doc["fdi"][key] = value
    with pytest.raises(ConfigError) as err:
        S.from_dict(doc, path=S.resolve("paper"))
    assert str(err.value) == f"fdi.{key}: got {value}; allowed: {words} [s]"


def test_the_method_needs_no_threshold_table_only_the_floor():
    sc = S.load("paper").with_overrides(method="conformance")
    table = sc.fdi.thresholds
    assert {table.threshold(u, None, 0.0, 2.0) for u in sc.ids} == {table.floor_m}
    assert {table.threshold(u, 3.0, 0.0, 2.0) for u in sc.ids} == {table.floor_m}


def test_gains_and_vehicle_are_the_agents():
    """The prediction uses the agents' own gains: other gains disobey at once (the test can fail)."""
    pts = np.array([SLOTS[u] for u in IDS])
    world = World(IDS, initial_states(IDS, pts, math.pi / 2, 2.0, V.d_m), V)
    agents = {u: AgentCore(u, RF[u], REF, G, V) for u in IDS}
    conf = Conformance(REF, Gains(alpha=G.alpha * 2), V, DT, SUB, 2.0)
    worst = 0.0
    for k in range(120):
        t = step_time(k, DT)
        obs = world.state_map()
        worst = max([worst] + [float(np.linalg.norm(v)) for v in conf.step(k, t, obs, RF, IDS).values()])
        world.step(t, np.array([agents[u].command(t, obs) for u in IDS]), DT, SUB)
    assert worst > 1e-3


def test_steps_a_late_monitor_did_not_see_are_flown_on_held_commands_and_never_judged():
    """Real time: a monitor that skips steps still judges, from the predictions started on fixes it saw."""
    pts = np.array([SLOTS[u] for u in IDS])
    world = World(IDS, initial_states(IDS, pts, math.pi / 2, 2.0, V.d_m), V, [Failure(1, 6.0, "stop")])
    agents = {u: AgentCore(u, RF[u], REF, G, V) for u in IDS}
    conf = Conformance(REF, G, V, DT, SUB, 2.0)
    seen = {}
    for k in range(300):
        t = step_time(k, DT)
        obs = world.state_map()
        if k % 3 != 1:  # one step in three is not seen
            seen[k] = conf.step(k, t, obs, RF, IDS)
        world.step(t, np.array([agents[u].command(t, obs) for u in IDS]), DT, SUB)
    judged = {k: v for k, v in seen.items() if v}
    assert judged and min(judged) >= 40  # a window of 2 s first
    before = [np.linalg.norm(v[u]) for k, v in judged.items() if k < 120 for u in v]
    assert max(before) < 0.05  # healthy: the interpolated commands are close to what the agents computed
    assert min(np.linalg.norm(v[1]) for k, v in judged.items() if k > 140 and 1 in v) > 0.5  # UAV 1 stopped
    assert max(np.linalg.norm(v[u]) for k, v in judged.items() if k > 140 for u in v if u != 1) < 0.05


def fly_late(seed: int, report: bool, failures=(), hang_s=None, steps=200, broadcasts: list | None = None):
    """Real time: each agent's command of a step comes late at random (a step or two, one in three), and the
    vehicle flies the newest that has come, as the simulator does; the monitor is told the step of the command
    each UAV flew (``command_stamp_s``) when ``report``.  ``hang_s``: UAV 2's agent sends nothing from then on
    (the vehicle holds its last command).  The residual norms (steps, 4); ``broadcasts``: where each step's
    ``(states, flown)`` goes."""
    rng = np.random.default_rng(seed)
    pts = np.array([SLOTS[u] for u in IDS])
    world = World(IDS, initial_states(IDS, pts, math.pi / 2, 2.0, V.d_m), V, failures)
    agents = {u: AgentCore(u, RF[u], REF, G, V) for u in IDS}
    conf = Conformance(REF, G, V, DT, SUB, 2.0)
    arriving: dict[int, list] = {u: [] for u in IDS}  # (the step it is in force from, its step, command)
    held = {u: (None, world.state_map()[u][3:5]) for u in IDS}
    flown: dict[int, int] = {}
    out = np.full((steps, len(IDS)), np.nan)
    for k in range(steps):
        t = step_time(k, DT)
        obs = world.state_map()
        vec = conf.step(k, t, obs, RF, IDS, flown if report else None)
        if broadcasts is not None:
            broadcasts.append((obs, dict(flown)))
        out[k] = [np.linalg.norm(vec[u]) if u in vec else np.nan for u in IDS]
        for u in IDS:
            if not (u == 2 and hang_s is not None and t >= hang_s):
                late = int(rng.choice([0, 0, 0, 0, 1, 2]))
                arriving[u].append((k + late, k, agents[u].command(t, obs)))
            for due, m, c in [a for a in arriving[u] if a[0] <= k]:
                arriving[u].remove((due, m, c))
                if held[u][0] is None or m > held[u][0]:
                    held[u] = (m, c)
        flown = {u: held[u][0] for u in IDS if held[u][0] is not None}
        world.step(t, np.array([held[u][1] for u in IDS]), DT, SUB)
    return out


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_in_real_time_a_uav_flying_a_late_command_obeys_the_law_of_the_step_it_reports(seed):
    assert np.nanmax(fly_late(seed, report=True)) < 1e-9
    # not told, the monitor predicts each UAV under the command of the step before, and the turn at 3 s shows it
    assert np.nanmax(fly_late(seed, report=False)) > 0.02


@pytest.mark.parametrize("seed", range(6))
def test_real_time_monitors_sharing_a_pool_each_at_its_own_steps_compute_what_each_computes_alone(seed):
    """Real time: a pod's monitors share one pool, each at the newest broadcast it has. They skip steps at random,
    are some steps apart, and one falls behind for a stretch by more than the pool keeps (keep_steps 2), so it
    comes back for predictions the pool has dropped and flies its own. Every residual is the one the monitor
    computes with a pool of its own, to the bit, late commands (``flown``) and a failure included."""
    rng = np.random.default_rng(seed)
    broadcasts: list = []
    fly_late(seed, report=True, failures=[Failure(3, 4.0, "stop")], steps=160, broadcasts=broadcasts)
    judged = [[1, 2, 3], [2, 4], IDS]
    shared = PredictionPool(keep_steps=2)
    together = [Conformance(REF, G, V, DT, SUB, 1.0, pool=shared) for _ in judged]
    alone = [Conformance(REF, G, V, DT, SUB, 1.0, pool=PredictionPool(keep_steps=2)) for _ in judged]
    events = []  # (when it is processed, monitor, step): each monitor's steps in order, at its own lag
    for i in range(len(judged)):
        steps = [k for k in range(len(broadcasts)) if k == 0 or rng.random() < 0.75]
        lags = rng.integers(0, 3, len(steps)) + np.where((np.array(steps) > 60) & (np.array(steps) < 90), 6 * i, 0)
        when = np.maximum.accumulate(np.array(steps) + lags)
        events += [(int(w), i, k) for w, k in zip(when, steps)]
    judged_any = 0
    for _, i, k in sorted(events):
        states, flown = broadcasts[k]
        va = together[i].step(k, step_time(k, DT), states, RF, judged[i], flown)
        vb = alone[i].step(k, step_time(k, DT), states, RF, judged[i], flown)
        assert va.keys() == vb.keys()
        for u in va:
            np.testing.assert_array_equal(va[u], vb[u])
        judged_any += len(va)
    assert judged_any > 300 and shared.flown_alone > 0  # the test reached both paths


def test_in_real_time_a_stopped_uav_and_one_whose_agent_hung_still_disobey():
    res = fly_late(1, report=True, failures=[Failure(1, 6.0, "stop")])
    k = int(6.0 / DT)
    assert np.nanmax(res[:k + 1]) < 1e-9 and res[k + 10, 0] > 0.5
    assert np.nanmax(res[k:, 1:]) < 1e-9
    # UAV 2's agent hangs before the turn: its vehicle holds the last command, which the law leaves within
    # COMMAND_AGE_S, and from then on it is predicted under what its law asks
    res = fly_late(1, report=True, hang_s=2.5)
    k = int(2.5 / DT)
    assert np.nanmax(res[:k + 1]) < 1e-9
    assert np.nanmax(res[k:, 1]) > 0.1 and np.nanmax(res[:, [0, 2]]) < 1e-9
