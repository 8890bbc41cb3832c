"""Radio ranging (formation_core.ranging) and the sensor_bias it detects."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_core import batch
from formation_core import scenario as S
from formation_core.dynamics import FAILURES, World
from formation_core.errors import ConfigError
from formation_core.fdi.monitor import MonitorCore
from formation_core.linearisation import output_point
from formation_core.ranging import (
    OffsetPool,
    Ranger,
    Ranges,
    RangingConfig,
    RangingLayout,
    fix_offsets,
    least_norm_rigid,
    ranging_rows,
)

pytestmark = pytest.mark.unit

SC = S.load("paper")


def positions_of(states: np.ndarray, ids=SC.ids) -> dict:
    return {u: states[r] for r, u in enumerate(ids)}


def test_the_ranges_are_the_true_distances_within_the_range_and_none_of_a_silent_uav():
    st0 = SC.initial_states()
    rg = Ranger(SC.ids, 20.0, RangingConfig(sigma_m=0.0), seed=1).measure(st0)
    for a, b, r in zip(rg.a, rg.b, rg.r_m):
        assert a < b and r == pytest.approx(np.hypot(*(st0[SC.ids.index(a), :2] - st0[SC.ids.index(b), :2])))
        assert r <= 20.0
    everyone = {(a, b) for a in SC.ids for b in SC.ids if a < b
                and np.hypot(*(st0[SC.ids.index(a), :2] - st0[SC.ids.index(b), :2])) <= 20.0}
    assert set(zip(rg.a, rg.b)) == everyone and len(rg) >= len(SC.ids)
    quiet = Ranger(SC.ids, 20.0, RangingConfig(sigma_m=0.0), seed=1).measure(st0, silent=(3,))
    assert set(zip(quiet.a, quiet.b)) == {p for p in everyone if 3 not in p}


def test_the_noise_is_seeded_and_does_not_depend_on_which_pairs_are_in_range():
    st0 = SC.initial_states()
    far = st0.copy()
    far[SC.ids.index(6), :2] += 500.0  # UAV 6 out of everyone's range: its pairs are not sent
    a = Ranger(SC.ids, 20.0, RangingConfig(), seed=7).measure(st0)
    b = Ranger(SC.ids, 20.0, RangingConfig(), seed=7).measure(far)
    kept = {(x, y): r for x, y, r in zip(b.a, b.b, b.r_m)}
    assert kept and all(6 not in p for p in kept)
    assert all(kept[(x, y)] == r for x, y, r in zip(a.a, a.b, a.r_m) if (x, y) in kept)
    assert Ranger(SC.ids, 20.0, RangingConfig(), seed=8).measure(st0).r_m != a.r_m


@pytest.mark.parametrize("sigma", [0.1, 2.0])
def test_a_range_is_never_negative_even_between_uavs_within_its_noise(sigma):
    """Two UAVs passing within the noise of each other (the formation flying over a stopped UAV): a range is a
    distance, measured as 0 where the noise takes it under 0 (the monitors drop a negative range as malformed);
    the other pairs keep their noisy draws."""
    close = SC.initial_states().copy()
    close[SC.ids.index(2), :2] = close[SC.ids.index(1), :2]
    ranger = Ranger(SC.ids, 20.0, RangingConfig(sigma_m=sigma), seed=5)
    steps = [ranger.measure(close) for _ in range(200)]
    pair = [dict(zip(zip(rg.a, rg.b), rg.r_m))[(1, 2)] for rg in steps]
    assert min(min(rg.r_m) for rg in steps) >= 0.0
    assert 60 < sum(r == 0.0 for r in pair) < 140  # the half of the draws under 0 (binomial, 200 draws)
    assert len({r for rg in steps for r in rg.r_m}) > 200  # the others are noisy draws, not clipped


@settings(max_examples=60, deadline=None)
@given(n=st.integers(6, 10), seed=st.integers(0, 10_000), bias=st.floats(2.0, 6.0),
       angle=st.floats(0.0, 2 * np.pi), which=st.integers(0, 9))
def test_one_offset_fix_gets_the_largest_estimate(n, seed, bias, angle, which):
    # a formation of n UAVs on a 12 m grid, jittered by up to 3 m, each ranging its neighbours within 30 m (at
    # least three, not in a line: what observes a fix in both directions; docs/design.md, "Sensor bias")
    rng = np.random.default_rng(seed)
    ids = tuple(range(1, n + 1))
    side = int(np.ceil(np.sqrt(n)))
    states = np.zeros((n, 5))
    states[:, :2] = 12.0 * np.array([(k % side, k // side) for k in range(n)]) + rng.uniform(-3.0, 3.0, (n, 2))
    ranges = Ranger(ids, 30.0, RangingConfig(sigma_m=0.0), seed).measure(states)
    j = ids[which % n]
    fix = states.copy()
    fix[ids.index(j), :2] += bias * np.array([np.cos(angle), np.sin(angle)])
    est = fix_offsets(ranges, positions_of(fix, ids))
    assert max(est, key=est.get) == j
    assert est[j] >= 0.45 * bias  # less than the offset: a common shift and turn of all fixes are not seen
    assert all(est[u] < 0.8 * est[j] for u in ids if u != j)


@settings(max_examples=40, deadline=None)
@given(n=st.integers(4, 30), seed=st.integers(0, 10_000), steps=st.integers(2, 6))
def test_a_layout_kept_from_step_to_step_changes_no_number(n, seed, steps):
    """A monitor keeps the pairs and columns of its members (RangingLayout) while the pairs in range stay: each
    step's estimate is exactly the one made without it, also when two fixes coincide, and a layout of other
    pairs or members is not used."""
    rng = np.random.default_rng(seed)
    ids = tuple(range(1, n + 1))
    side = int(np.ceil(np.sqrt(n)))
    grid = np.zeros((n, 5))
    grid[:, :2] = 12.0 * np.array([(k % side, k // side) for k in range(n)]) + rng.uniform(-1.5, 1.5, (n, 2))
    ranger = Ranger(ids, 20.0, RangingConfig(sigma_m=0.1), seed)
    members = sorted(rng.choice(ids, size=max(2, n - 2), replace=False).tolist())
    pool, layout = OffsetPool(), None
    for step in range(steps):
        true = grid.copy()
        true[:, :2] += 0.2 * step  # the formation flies on; the pairs in range stay
        fixes = {u: true[u - 1] + np.r_[rng.normal(0, 0.1, 2), 0, 0, 0] for u in ids}
        if step == steps - 1:
            fixes[members[1]] = fixes[members[0]].copy()  # two fixes at one point: that pair is left out
        ranges = ranger.measure(true)
        layout = layout if layout is not None and layout.fits(ranges, members) else RangingLayout(ranges, members)
        want = fix_offsets(ranges, fixes, members)
        assert fix_offsets(ranges, fixes, members, layout) == want
        assert pool.get(ranges, fixes, members) == want
    other = Ranges(a=ranges.a[1:], b=ranges.b[1:], r_m=ranges.r_m[1:])
    assert not layout.fits(other, members) and not layout.fits(ranges, members[1:])
    assert fix_offsets(other, fixes, members, layout) == fix_offsets(other, fixes, members)


@settings(max_examples=40, deadline=None)
@given(n=st.integers(3, 40), seed=st.integers(0, 10_000), monitors=st.integers(1, 12), steps=st.integers(1, 3))
def test_the_systems_of_many_monitors_solved_together_are_each_the_one_solved_alone(n, seed, monitors, steps):
    """A process's monitors ask their ranging systems of one pool and the first take solves all of them at once
    (offsets_together): each estimate is, to the bit, fix_offsets of that monitor alone, for member sets that
    hold the UAVs rigid or not (a UAV with one range, a line of UAVs: the gelsy path), with two fixes at one point,
    with no pair at all, and with the same system asked twice (solved once)."""
    rng = np.random.default_rng(seed)
    ids = tuple(range(1, n + 1))
    side = int(np.ceil(np.sqrt(n)))
    grid = np.zeros((n, 5))
    grid[:, :2] = 12.0 * np.array([(k % side, k // side) for k in range(n)]) + rng.uniform(-1.5, 1.5, (n, 2))
    if rng.random() < 0.3:
        grid[:, 1] = 0.0  # a line: ranges that leave the UAVs free to bend
    ranger = Ranger(ids, 20.0, RangingConfig(sigma_m=0.1), seed)
    sets = [sorted(rng.choice(ids, size=int(rng.integers(1, n + 1)), replace=False).tolist())
            for _ in range(monitors)]
    pool = OffsetPool()
    for step in range(steps):
        true = grid.copy()
        true[:, :2] += 0.2 * step
        fixes = {u: true[u - 1] + np.r_[rng.normal(0, 0.1, 2), 0, 0, 0] for u in ids}
        if rng.random() < 0.3 and n >= 2:
            fixes[2] = fixes[1].copy()  # two fixes at one point
        ranges = ranger.measure(true)
        views = [fixes if rng.random() < 0.5 else {u: fixes[u] for u in members} for members in sets]
        asks = [pool.ask(ranges, view, members) for view, members in zip(views, sets)]
        again = pool.ask(ranges, views[-1], sets[-1])
        assert again is asks[-1]
        got = [pool.take(a) for a in asks]
        assert got == [fix_offsets(ranges, view, members) for view, members in zip(views, sets)]
        # the same as the arrays a monitor reads: the UAVs ranged and their offsets, in that order
        for a, value in zip(asks, got):
            ranged, offsets = pool.take_arrays(a)
            assert list(ranged) == list(value) and offsets.tolist() == list(value.values())


def linearised(xy: np.ndarray, pairs: list, rng) -> tuple:
    """The inputs of least_norm_rigid for UAVs at ``xy`` (rows) and their ``pairs`` of rows, ranges noisy."""
    ja, jb = np.array([a for a, _ in pairs]), np.array([b for _, b in pairs])
    diff = xy[ja] - xy[jb]
    dist = np.hypot(diff[:, 0], diff[:, 1])
    return ja, jb, diff / dist[:, None], rng.normal(0.0, 0.3, size=len(pairs))


@settings(max_examples=60, deadline=None)
@given(n=st.integers(4, 40), seed=st.integers(0, 10_000))
def test_on_rigid_ranges_the_fast_solve_is_taken_and_is_the_least_norm_solution(n, seed):
    """A jittered 12 m grid ranging within 20 m (its sides and diagonals) is rigid: the Cholesky solve with the
    shift and the turn fixed is taken, and equals the pseudo-inverse's solution."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n)))
    xy = 12.0 * np.array([(k % side, k // side) for k in range(n)], dtype=float) + rng.uniform(-1.5, 1.5, (n, 2))
    pairs = [(a, b) for a in range(n) for b in range(a + 1, n) if np.hypot(*(xy[a] - xy[b])) <= 20.0]
    ja, jb, unit, rhs = linearised(xy, pairs, rng)
    if any(np.sum((ja == u) | (jb == u)) < 2 for u in range(n)):
        return  # a corner of a ragged last row with one range: not rigid (the next test)
    got = least_norm_rigid(ja, jb, unit, rhs, xy)
    assert got is not None
    want = np.linalg.pinv(ranging_rows(ja, jb, unit, n)) @ rhs
    assert np.abs(got - want).max() < 1e-9


@settings(max_examples=40, deadline=None)
@given(n=st.integers(4, 30), seed=st.integers(0, 10_000))
def test_ranges_that_leave_a_uav_free_are_declined_by_the_fast_solve(n, seed):
    """One UAV with a single range can move at right angles to it unseen: the fast solve declines (its answer would
    not be the least-norm one), and fix_offsets' answer is still the pseudo-inverse's."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n)))
    xy = 12.0 * np.array([(k % side, k // side) for k in range(n)], dtype=float) + rng.uniform(-1.5, 1.5, (n, 2))
    xy = np.vstack([xy, xy[0] + [-15.0, -3.0]])  # UAV n, ranged by UAV 0 alone
    pairs = [(a, b) for a in range(n) for b in range(a + 1, n) if np.hypot(*(xy[a] - xy[b])) <= 20.0] + [(0, n)]
    ja, jb, unit, rhs = linearised(xy, pairs, rng)
    assert least_norm_rigid(ja, jb, unit, rhs, xy) is None
    ids = list(range(1, n + 2))
    ranges = Ranges(a=tuple(int(a) + 1 for a in ja), b=tuple(int(b) + 1 for b in jb),
                    r_m=tuple(float(r) for r in rhs + np.hypot(*(xy[ja] - xy[jb]).T)))
    got = fix_offsets(ranges, {u: xy[u - 1] for u in ids})
    want = (np.linalg.pinv(ranging_rows(ja, jb, unit, n + 1)) @ rhs).reshape(-1, 2)
    assert all(got[u] == pytest.approx(float(np.hypot(*want[u - 1])), abs=1e-9) for u in ids)


@settings(max_examples=60, deadline=None)
@given(n=st.integers(3, 14), seed=st.integers(0, 10_000), keep=st.floats(0.2, 1.0))
def test_the_estimate_is_the_least_norm_solution_of_the_linearised_ranges(n, seed, keep):
    """gelsy's least-norm solution equals the SVD's (the pseudo-inverse), also where the ranges leave a
    UAV free to move (one range only, or a UAV left out): the same estimates to 1e-9 m, and to what the
    conditioning allows beyond it (n=9, seed=594, keep=0.4375, drawn in a CI run, has a singular value of 9e-4
    next to ones of 2, offsets of 27 m from 0.5 m of error, and the two differ by 1.5e-9 m)."""
    rng = np.random.default_rng(seed)
    ids = list(range(1, n + 1))
    xy = rng.uniform(-20, 20, size=(n, 2))
    pairs = [(a, b) for a in ids for b in ids if a < b and rng.random() < keep]
    if not pairs:
        pairs = [(1, 2)]
    true = xy + rng.normal(0, 0.5, size=(n, 2))
    r = [float(np.hypot(*(true[a - 1] - true[b - 1]))) for a, b in pairs]
    ranges = Ranges(a=tuple(a for a, _ in pairs), b=tuple(b for _, b in pairs), r_m=tuple(r))
    got = fix_offsets(ranges, {u: xy[u - 1] for u in ids})
    # the same linear system, solved by the pseudo-inverse
    cols = sorted({u for p in pairs for u in p})
    A = np.zeros((len(pairs), 2 * n))
    rhs = np.zeros(len(pairs))
    for k, (a, b) in enumerate(pairs):
        d = xy[a - 1] - xy[b - 1]
        unit = d / np.hypot(*d)
        A[k, 2 * (a - 1):2 * a], A[k, 2 * (b - 1):2 * b] = -unit, unit
        rhs[k] = r[k] - np.hypot(*d)
    x = np.linalg.pinv(A) @ rhs
    want = x.reshape(-1, 2)
    sv = np.linalg.svd(A, compute_uv=False)
    sv = sv[sv > 1e-10 * sv[0]]
    tol = 1e-9 + 1e-12 * (sv[0] / sv[-1]) * float(np.linalg.norm(x))  # about 5,000 eps of the conditioning
    assert sorted(got) == cols
    for u in cols:
        assert got[u] == pytest.approx(float(np.hypot(*want[u - 1])), abs=tol)


def test_a_common_shift_of_every_fix_is_invisible_to_ranges():
    st0 = SC.initial_states()
    ranges = Ranger(SC.ids, 20.0, RangingConfig(sigma_m=0.0), 1).measure(st0)
    shifted = st0.copy()
    shifted[:, :2] += [7.0, -3.0]
    assert max(fix_offsets(ranges, positions_of(shifted)).values()) < 1e-9


def test_with_the_calibrated_noise_no_healthy_estimate_comes_near_the_threshold():
    st0 = SC.initial_states()
    ranger = Ranger(SC.ids, SC.fdi.detect_range_m, SC.ranging, seed=3)
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(2000):  # 100 s of steps
        obs = st0.copy()
        obs[:, :2] += rng.normal(0.0, 0.1, size=(len(SC.ids), 2))
        worst = max(worst, max(fix_offsets(ranger.measure(st0), positions_of(obs)).values()))
    assert worst < 0.8 * SC.fdi.ranging_threshold_m


def test_only_pairs_of_members_count():
    rg = Ranges(a=(1, 1), b=(2, 3), r_m=(10.0, 10.0))
    pos = {1: np.zeros(2), 2: np.array([10.0, 0.0]), 3: np.array([0.0, 14.0])}
    assert set(fix_offsets(rg, pos, members=[1, 2])) == {1, 2}
    assert fix_offsets(rg, pos, members=[2, 3]) == {}


def test_a_sensor_bias_offsets_the_broadcast_not_the_vehicle():
    kind = FAILURES["sensor_bias"]
    assert kind.command is None and kind.default == 3.0 and kind.unit == "m"
    w = World(SC.ids, SC.initial_states(), SC.vehicle, [S.Failure(2, 1.0, "sensor_bias", 4.0)])
    assert w.fix_offsets(0.95) is None
    off = w.fix_offsets(1.0)
    assert off[SC.ids.index(2)].tolist() == [4.0, 0.0] and np.count_nonzero(off) == 1


@pytest.mark.parametrize("uav, t", [(1, 2.0), (3, 6.0), (6, 10.0)])
def test_a_sensor_bias_is_isolated_by_the_ranges_in_time(uav, t):
    sc = SC.with_overrides(noise_sigma_m=0.1, failures=[S.Failure(uav, t, "sensor_bias")], duration_s=t + 8)
    got = batch.run(sc)
    assert [(i.failed, i.cause) for i in got.isolations] == [(uav, "ranging")]
    assert sc.fdi.buffer_s <= got.isolations[0].time_s - t <= sc.fdi.buffer_s + 2.0


def test_the_ranges_timer_goes_on_over_an_isolation_on_other_evidence():
    # UAV 2's fix offset from 2 s; UAV 3 silent from 4 s, isolated at 4.95 s on the silence deadline: the
    # ranges' evidence is not the graph's, so UAV 2 is still isolated T_buffer after its own onset
    sc = SC.with_overrides(noise_sigma_m=0.1, duration_s=10.0,
                           failures=[S.Failure(2, 2.0, "sensor_bias"), S.Failure(3, 4.0, "radio_loss")])
    got = batch.run(sc)
    assert [(i.failed, i.cause) for i in got.isolations] == [(3, "silence"), (2, "ranging")]
    assert sc.fdi.buffer_s <= got.isolations[1].time_s - 2.0 <= sc.fdi.buffer_s + 2.0


def test_solving_the_ranges_and_predictions_once_the_answer_is_out_changes_no_number(monkeypatch):
    """A node solves a step's ranging evidence and flies the conformance index's next predictions after its
    answer is out (MonitorCore.settle right after the step); ``sim`` leaves both to the next step, which settles
    them first: the same isolations, entries and states.  A sensor_bias (isolated by the ranges) and a silent UAV
    (whose isolation resets the timers)."""
    from formation_core.fdi.monitor import MonitorCore

    sc = SC.with_overrides(noise_sigma_m=0.1, duration_s=10.0,
                           failures=[S.Failure(2, 2.0, "sensor_bias"), S.Failure(3, 4.0, "radio_loss")])
    lazy = batch.run(sc)
    step = MonitorCore.step
    solved_late = []

    def eager(self, *args, **kwargs):
        out = step(self, *args, **kwargs)
        solved_late.append(self._ranging_due is not None and bool(self.conformance.pool._asked))
        self.settle()
        assert self._ranging_due is None and not self.conformance.pool._asked
        return out

    monkeypatch.setattr(MonitorCore, "step", eager)
    now = batch.run(sc)
    assert any(solved_late)  # the step left its solve to later
    assert [(i.failed, i.cause) for i in lazy.isolations] == [(3, "silence"), (2, "ranging")]
    assert [(i.failed, i.time_s, i.cause) for i in now.isolations] == \
        [(i.failed, i.time_s, i.cause) for i in lazy.isolations]
    assert now.fdi == lazy.fdi and np.array_equal(now.states, lazy.states)


def test_without_ranges_a_sensor_bias_is_never_seen():
    sc = SC.with_overrides(noise_sigma_m=0.1, failures=[S.Failure(2, 2.0, "sensor_bias")], duration_s=20.0)
    blind = batch.run(dataclasses.replace(sc, ranging=RangingConfig(enabled=False)))
    assert blind.isolations == []  # the broadcast alone shows a healthy formation
    ref = SC.reference().sample(float(blind.times[-1]))
    slot = ref.centre + ref.slots[ref.row(2)]
    true_point = output_point(blind.states[-1, SC.ids.index(2)], SC.vehicle.d_m)[0]
    # while the real UAV sits the offset west of its slot (its controller put its wrong fix on the slot)
    np.testing.assert_allclose(true_point - slot, [-FAILURES["sensor_bias"].default, 0.0], atol=0.3)


@pytest.mark.parametrize("raw, words", [
    ({"sigma_m": -1}, "ranging.sigma_m: got -1; allowed: a noise in [0, 10] [m]"),
    ({"enabled": "yes"}, "ranging.enabled: got 'yes'; allowed: true or false"),
    ({"range_m": 5}, "range_m"),
])
def test_a_bad_ranging_section_names_the_key(raw, words):
    with pytest.raises(ConfigError, match=words.replace("[", r"\[").replace("]", r"\]")):
        S.parse_ranging(raw)


@pytest.mark.parametrize("period, words", [
    (0.07, "ranging.period_s: got 0.07; allowed: a whole number of control periods (dt_s = 0.05 s: 0.05, 0.1, 0.15"),
    (0.02, "ranging.period_s: got 0.02; allowed: a whole number of control periods"),
    (-0.1, "ranging.period_s: got -0.1; allowed: a time in (0, 60] [s]"),
    ("fast", "ranging.period_s: got 'fast'; allowed: a time in (0, 60] [s]"),
])
def test_a_ranging_period_that_is_no_whole_number_of_control_periods_names_the_key(tmp_path, period, words):
    raw = yaml.safe_load(SC.path.read_text())
    raw["ranging"]["period_s"] = period
    raw["fdi"]["thresholds_file"] = str(SC.path.parent / "paper.thresholds.yaml")
    path = tmp_path / "rounds.yaml"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError, match=words.replace("[", r"\[").replace("]", r"\]").replace("(", r"\(")
                       .replace(")", r"\)")):
        S.load(path)


def test_a_round_of_ranges_every_few_steps_is_measured_on_those_steps_and_its_evidence_holds_between(monkeypatch):
    """``ranging.period_s`` of four control periods: the ranges are drawn at steps 0, 4, 8, ... only, every monitor
    solves its ranging evidence on those steps only, and a sensor_bias is still isolated in time (its timer runs
    from the first round over the threshold to the first round T_buffer later); one of one control period is the
    run without a period, to the bit."""
    sc = SC.with_overrides(noise_sigma_m=0.1, failures=[S.Failure(2, 2.0, "sensor_bias")], duration_s=9.0)
    measured, solved = [], []
    measure, settle = Ranger.measure, MonitorCore.settle_ranging

    def spy_measure(self, states, silent=()):
        measured.append(len(measured))
        return measure(self, states, silent)

    def spy_settle(self):
        if self._ranging_due is not None:
            solved.append(round(self._ranging_due[0] / sc.dt_s))
        settle(self)

    monkeypatch.setattr(Ranger, "measure", spy_measure)
    monkeypatch.setattr(MonitorCore, "settle_ranging", spy_settle)
    rounds = batch.run(dataclasses.replace(sc, ranging=RangingConfig(period_s=0.2)))
    assert len(measured) == sc.n_steps // 4 + 1
    assert solved and all(k % 4 == 0 for k in solved)
    assert [(i.failed, i.cause) for i in rounds.isolations] == [(2, "ranging")]
    assert sc.fdi.buffer_s <= rounds.isolations[0].time_s - 2.0 <= sc.fdi.buffer_s + 0.2 + 2 * sc.dt_s
    monkeypatch.undo()
    every = batch.run(sc)
    same = batch.run(dataclasses.replace(sc, ranging=RangingConfig(period_s=sc.dt_s)))
    assert [(i.failed, i.time_s) for i in same.isolations] == [(i.failed, i.time_s) for i in every.isolations]
    assert same.fdi == every.fdi and np.array_equal(same.states, every.states)
