"""Local information (fdi.local): what a monitor hears does not grow with N, holds every entry its
decisions need, and the local decisions fly the same numbers as the formation-wide ones."""

from dataclasses import replace

import numpy as np
import pytest
import yaml

from formation_core import batch, generate
from formation_core import scenario as S
from formation_core.dynamics import Failure
from formation_core.fdi.indices import IndexEntry, index_members
from formation_core.fdi.monitor import MonitorCore
from formation_core.fdi.neighbourhood import TWIN_HOPS, neighbourhood, observers, twin_members

pytestmark = pytest.mark.unit

SPACING = 14.0
RANGE = 1.5 * SPACING  # what `scenario new` writes


def _formation(n, shape="wedge", k=2):
    pts = generate.slots(n, shape, SPACING)
    return pts, generate.receive_from(pts, k)


@pytest.mark.parametrize("twin_hops", [0, TWIN_HOPS])  # the conformance index, the residual's twin
@pytest.mark.parametrize("shape", ["wedge", "grid", "ring"])
def test_what_a_monitor_hears_and_sees_stays_flat_from_25_to_200_uavs(shape, twin_hops):
    size = {}
    for n in (25, 50, 100, 200):
        pts, rf = _formation(n, shape)
        areas = [neighbourhood(u, rf, pts, RANGE, twin_hops) for u in rf]
        size[n] = (max(len(a.hears) for a in areas), max(len(a.sees) for a in areas))
        assert all(a.uav not in a.hears and a.uav in a.sees and set(a.hears) <= set(a.sees) for a in areas)
    # set by the range and the degree: the same at 200 UAVs as at 100; heard, within one of 25's
    assert size[200] == size[100] and size[200][0] <= size[25][0] + 1, size
    assert size[200][0] < 20 + 10 * twin_hops and size[200][1] < 40


@pytest.mark.parametrize("n", [6, 25, 100])
def test_every_entry_about_a_uav_a_monitor_judges_comes_from_a_monitor_it_hears(n):
    pts, rf = _formation(n)
    members = {i: set(index_members(i, rf)) for i in rf}  # whose entries monitor i computes (Eq. 26's members)
    for m in rf:
        area = neighbourhood(m, rf, pts, RANGE)
        heard = {m, *area.hears}
        for j in members[m]:
            owners = {i for i in rf if j in members[i]}
            assert owners <= heard, (m, j, owners - heard)
            assert set(rf[j]) <= set(area.sees)  # the law of j reads its neighbours' states
        near = [u for u in rf if u != m and np.hypot(*np.subtract(pts[u], pts[m])) <= RANGE]
        assert set(near) <= set(area.hears)  # Eq. 32's candidates: their rows come with their entries


def test_observers_are_the_uavs_that_receive_from_each():
    rf = {1: [2, 3], 2: [1], 3: [1, 2]}
    assert observers(rf) == {1: (2, 3), 2: (1, 3), 3: (1,)}


def _core(sc, uav):
    return MonitorCore(uav, sc.receive_from, sc.reference(), sc.fdi, sc.vehicle, sc.gains, sc.dt_s, sc.substeps)


def test_a_local_monitor_leaves_out_the_entries_and_states_of_the_uavs_it_does_not_hear():
    pts, rf = _formation(25)
    text = generate.generate("n25", 25, failures=()).text
    sc = S.from_dict(yaml.safe_load(text), require_thresholds=False)
    m = 1
    core, twin = _core(sc, m), _core(sc, m)
    far = [u for u in sc.ids if u not in core.sees]
    assert far and core.hears != tuple(u for u in sc.ids if u != m)
    states = {u: x for u, x in zip(sc.ids, sc.initial_states())}
    # a far monitor shouting that a far UAV has been far over its threshold for a minute
    bogus = IndexEntry(owner=far[0], members=(far[-1],), value_m=50.0, normalised_m=50.0, threshold_m=0.1,
                       over=True, seconds_over_s=60.0)
    for k in range(3):
        t = k * sc.dt_s
        near = {u: x for u, x in states.items() if u in core.sees}
        a = core.step(t, states, {far[0]: (0, (bogus,), (), ())} if k else {})
        b = twin.step(t, near, {})
        assert a.isolation is None and a.entries == b.entries and a.row == b.row == tuple(rf[m])


def test_local_decisions_fly_the_numbers_of_the_formation_wide_ones_on_a_generated_12_uav_flight():
    text = generate.generate("n12", 12, failures=(Failure(5, 8.0),), duration_s=17.0).text
    sc = S.from_dict(yaml.safe_load(text), require_thresholds=False)
    runs = {local: batch.run(replace(sc, fdi=replace(sc.fdi, local=local))) for local in (False, True)}
    wide, local = runs[False], runs[True]
    assert [i.failed for i in local.isolations] == [5]
    assert np.array_equal(wide.states, local.states)
    assert [(i.failed, i.time_s, i.receive_from) for i in wide.isolations] == \
        [(i.failed, i.time_s, i.receive_from) for i in local.isolations]
    hears = {u: _core(sc, u).hears for u in sc.ids}
    assert min(len(h) for h in hears.values()) < len(sc.ids) - 1  # some monitor does not hear them all


def test_local_residual_decisions_isolate_as_the_formation_wide_ones_with_a_twin_of_the_judged_uavs_only(tmp_path):
    from formation_tools.calibrate import floor_table

    path = tmp_path / "n12.yaml"
    path.write_text(generate.generate("n12", 12, failures=(Failure(5, 8.0),), duration_s=17.0).text)
    sc = S.load(str(path), require_thresholds=False)
    (tmp_path / "n12.thresholds.yaml").write_text(yaml.safe_dump(floor_table(sc), sort_keys=False))
    sc = S.load(str(path))
    runs = {local: batch.run(replace(sc, fdi=replace(sc.fdi, method="residual", local=local)))
            for local in (False, True)}
    wide, local = runs[False], runs[True]
    assert [i.failed for i in local.isolations] == [5]
    assert [(i.failed, i.time_s, i.receive_from) for i in wide.isolations] == \
        [(i.failed, i.time_s, i.receive_from) for i in local.isolations]
    monitors = batch.make_monitors(replace(sc, fdi=replace(sc.fdi, method="residual")))
    assert all(m.local for m in monitors.values())
    sizes = []  # what a monitor hears and sees does not grow with N (above); the twin is within it
    for u, m in monitors.items():
        m.step(0.0, dict(zip(sc.ids, sc.initial_states())), {})
        # the UAVs it judges and those they receive from; their rows from their own monitors
        assert m.twin.order == twin_members(u, sc.receive_from) and set(index_members(u, sc.receive_from)) <= \
            set(m.twin.order) <= {u, *m.hears}
        assert set(m.twin.boundary) <= set(m.sees) - set(m.twin.order)
        sizes.append((len(m.twin.order), len(m.twin.boundary)))
    assert max(a + b for a, b in sizes) < len(sc.ids) and max(a for a, _b in sizes) > 3 and max(b for _a, b in sizes)


@pytest.mark.slow
def test_a_100_uav_formation_isolates_its_stopped_uav_and_reforms(tmp_path):
    from formation_core.fdi.isolation import DETECTION_SLACK_S
    from formation_tools import results

    onset, failed = 6.0, 50  # in the middle of the wedge; 340 steps, about 40 s here
    text = generate.generate("n100", 100, failures=(Failure(failed, onset),), duration_s=17.0).text
    sc = S.from_dict(yaml.safe_load(text), require_thresholds=False)
    assert sc.fdi.local and sc.fdi.method == "conformance"
    rec = batch.run(sc)
    assert [i.failed for i in rec.isolations] == [failed]
    iso = rec.isolations[0]
    assert sc.fdi.buffer_s <= iso.time_s - onset <= sc.fdi.buffer_s + DETECTION_SLACK_S
    assert iso.report.stable and failed not in iso.receive_from
    assert all(failed not in row for row in iso.receive_from.values())
    lost = [u for u, row in sc.receive_from.items() if failed in row]
    assert lost and all(iso.receive_from[u] for u in lost)  # every UAV that heard it hears another now
    errors = np.delete(results.formation_errors(rec), sc.ids.index(failed), axis=1)  # the survivors'
    before = errors[round(iso.time_s / sc.dt_s) - 1]
    assert before.max() > 1.0  # the stopped UAV dragged its neighbours off their slots until its isolation
    assert errors[-1].max() < 0.2, errors[-1].max()  # re-formed: every survivor within 0.2 m of its slot
    assert max(len(_core(sc, u).hears) for u in (1, 50, 100)) <= 15


def test_judges_that_cross_their_ranging_evidence_at_different_steps_agree_within_a_few_steps():
    """Each monitor solves the radio ranges over its own neighbourhood, so the judges of a biased UAV can
    convict it a step or two apart; the one that has not yet hears of it, and the record's graph never
    holds the isolated UAV."""
    sc = S.load("paper").with_overrides(failures=[S.Failure(3, 30.0, "sensor_bias")], duration_s=38.0,
                                        noise_sigma_m=0.1)  # as evaluate flies it
    monitors = batch.make_monitors(sc)
    judges = [u for u in sc.ids if 3 in sc.receive_from[u]] + [3]
    rec = batch.run(sc)
    assert [i.failed for i in rec.isolations] == [3]
    iso = rec.isolations[0]
    assert 5.0 <= iso.time_s - 30.0 <= 7.0
    assert 3 not in iso.receive_from and all(3 not in row for row in iso.receive_from.values())
    assert all(3 not in row for t in rec.topology[1:] for row in t.receive_from.values())
    assert set(judges) == {1, 3, 6} and all(m.local for m in monitors.values())



@pytest.mark.parametrize("method", ["conformance", "residual"])
def test_a_monitor_sees_every_uav_the_rows_it_needs_name_after_an_eq32_link_reaches_past_it(tmp_path, method):
    # a generated grid of 25 UAVs with 3 neighbours: with the residual index, monitor 25 hearing that UAV 14 was
    # removed rewires 14's receivers to UAVs (8, 12) beyond its initial neighbourhood, which its twin reads
    from formation_tools.calibrate import floor_table

    path = tmp_path / "g25.yaml"
    path.write_text(generate.generate("g25", 25, shape="grid", neighbours=3, failures=()).text)
    sc = S.load(str(path), require_thresholds=False)
    (tmp_path / "g25.thresholds.yaml").write_text(yaml.safe_dump(floor_table(sc), sort_keys=False))
    sc = S.load(str(path))
    sc = replace(sc, fdi=replace(sc.fdi, method=method))
    states = dict(zip(sc.ids, sc.initial_states()))
    widened = []
    for m in (25, 13, 1):
        for f in sorted(set(_core(sc, m).hears) - {m}):
            core = _core(sc, m)
            before = set(core.sees)
            core.step(0.0, states, {})
            core.step(sc.dt_s, states, {f: (0, (), tuple(sc.receive_from[f]), ((f, False),))})
            assert f in core.removed
            core.step(2 * sc.dt_s, states, {})
            members = twin_members(m, core.rows) if method == "residual" else index_members(m, core.rows)
            assert {n for j in members for n in core.rows[j]} <= set(core.sees)
            if method == "residual":
                assert core.twin.unseen == ()  # restarted on the new rows, every member's neighbour in view
            widened += [(m, f)] if set(core.sees) > before else []
    if method == "residual":
        assert (25, 14) in widened
