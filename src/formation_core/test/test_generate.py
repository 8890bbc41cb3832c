"""The scenario generator (formation_core.generate): layouts, graphs and gains for any N."""

import math

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_core import generate as G
from formation_core import scenario as S
from formation_core.consensus import Gains
from formation_core.graph import has_spanning_tree, stability

pytestmark = pytest.mark.unit


@st.composite
def layouts(draw, max_n=40):
    n = draw(st.integers(2, max_n))
    shape = draw(st.sampled_from(G.SHAPES))
    k = draw(st.integers(1, min(4, n - 1)))
    spacing = draw(st.sampled_from([5.0, 10.0, 14.0]))
    return n, shape, k, spacing


@settings(max_examples=40, deadline=None)
@given(layouts())
def test_the_graph_has_a_spanning_tree_rows_of_at_most_k_and_is_stable_on_every_single_failure(case):
    n, shape, k, spacing = case
    pts = G.slots(n, shape, spacing)
    assert sorted(pts) == list(range(1, n + 1))
    rf = G.receive_from(pts, k)
    ids = sorted(rf)
    assert has_spanning_tree(rf, ids)
    assert all(1 <= len(row) <= k and i not in row for i, row in rf.items())
    choice = G.find_gains(rf, pts, G.RANGE_PER_SPACING * spacing)
    tops = G.single_failure_topologies(rf, pts, G.RANGE_PER_SPACING * spacing)
    assert len(tops) == (n + 1 if n > 2 else 1)  # reachable_topologies stops at two UAVs
    g = choice.gains
    for _seq, rows in tops:
        assert stability(rows, sorted(rows), g.alpha, g.beta, g.gamma).margin <= -G.MIN_MARGIN


@settings(max_examples=30, deadline=None)
@given(layouts())
def test_slots_are_distinct_and_neighbours_spacing_apart(case):
    n, shape, _k, spacing = case
    p = np.array(list(G.slots(n, shape, spacing).values()))
    d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2) + np.eye(n) * 1e9
    assert d.min(axis=1).max() == pytest.approx(spacing, rel=1e-9)  # every UAV's nearest is `spacing` away
    assert d.min() >= spacing * (1 - 1e-9)


def test_every_row_holds_its_k_nearest_but_for_the_spanning_tree_link():
    pts = G.slots(25, "grid", 10.0)
    rf = G.receive_from(pts, 3)
    parent = G.spanning_parents(pts)
    p = {u: np.array(v) for u, v in pts.items()}
    for i, row in rf.items():
        dists = sorted(round(float(np.linalg.norm(p[j] - p[i])), 9) for j in pts if j != i)
        others = [j for j in row if j != parent.get(i)]
        assert all(round(float(np.linalg.norm(p[j] - p[i])), 9) <= dists[2] for j in others)
        if i in parent:
            assert parent[i] in row


def test_six_in_a_wedge_at_14_m_are_the_papers_slots():
    paper = S.load("paper")
    assert G.slots(6, "wedge", 14.0) == dict(paper.slots)


def test_the_written_file_is_a_valid_scenario_with_what_was_asked(tmp_path):
    turns = (G.parse_turn("30:90:11"), G.parse_turn("60:-45:10"))
    gen = G.generate("gen12", 12, "ring", 3, 10.0, turns, seed=4, duration_s=100.0)
    path = tmp_path / "gen12.yaml"
    path.write_text(gen.text)
    sc = S.load(str(path), require_thresholds=False)
    assert sc.ids == tuple(range(1, 13)) and dict(sc.receive_from) == {i: tuple(r) for i, r in gen.receive_from.items()}
    assert [(t.start_s, t.angle_rad, t.rate_rad_s) for t in sc.turns] == [(t.start_s, t.angle_rad, t.rate_rad_s)
                                                                           for t in turns]
    assert len(sc.failures) == 1 and sc.failures[0].time_s == 60.0 and sc.seed == 4
    assert sc.gains == gen.choice.gains and sc.duration_s == 100.0
    assert yaml.safe_load(gen.text)["fdi"]["thresholds_file"] == "gen12.thresholds.yaml"
    assert gen.text.count("#") > 10  # commented as paper.yaml is


def test_gains_that_are_unstable_somewhere_are_refused_naming_the_topology():
    pts = G.slots(8, "ring", 10.0)
    rf = {i: [i % 8 + 1] for i in pts}  # a directed ring: complex Laplacian eigenvalues
    weak = Gains(0.05, 20.0, 0.05)
    assert stability(rf, sorted(rf), weak.alpha, weak.beta, weak.gamma).margin > 0  # the premise
    with pytest.raises(G.GenerateError, match=r"no gains are stable .*alpha=0.05 beta=20 gamma=0.05: margin \+"):
        G.find_gains(rf, pts, 15.0, (weak,))


@pytest.mark.parametrize("call, words", [
    (lambda: G.slots(1, "wedge", 14.0), "--uavs: got 1; allowed: an integer from 2 to 255"),
    (lambda: G.slots(300, "wedge", 14.0), "--uavs: got 300"),
    (lambda: G.slots(6, "star", 14.0), "--shape: got 'star'; allowed: one of ['wedge', 'grid', 'ring']"),
    (lambda: G.slots(6, "grid", -1.0), "--spacing: got -1.0; allowed: a distance from 0.5 to 1000 m"),
    (lambda: G.receive_from(G.slots(6, "grid", 5.0), 6), "--neighbours: got 6; allowed: an integer from 1 to 5"),
    (lambda: G.receive_from(G.slots(6, "grid", 5.0), 0), "--neighbours: got 0"),
    (lambda: G.parse_turn("40"), "--turns 40: got '40'; allowed: START:ANGLE[:RATE]"),
    (lambda: G.parse_turn("40:0"), "--turns 40:0"),
    (lambda: G.generate("a b", 6), "NAME: got 'a b'"),
])
def test_bad_values_name_the_option_the_value_and_what_is_allowed(call, words):
    with pytest.raises(G.GenerateError) as exc:
        call()
    assert words in str(exc.value)


def test_the_failed_uav_is_drawn_from_the_seed():
    ids = list(range(1, 31))
    assert G.default_failure(ids, 3) == G.default_failure(ids, 3)
    assert len({G.default_failure(ids, s).uav for s in range(10)}) > 1
    assert math.isfinite(G.default_failure(ids, 3).time_s)


@settings(max_examples=30, deadline=None)
@given(layouts())
def test_a_turn_without_a_rate_keeps_every_slot_within_the_command_limit(case):
    n, shape, _k, spacing = case
    pts = G.slots(n, shape, spacing)
    rate = math.radians(G.turn_rate_deg_s(pts))
    r_max = max(math.hypot(x, y) for x, y in pts.values())
    assert rate <= math.radians(G.PAPER_RATE_DEG_S)
    assert 2.0 + rate * r_max <= 5.0 - 0.1 * 3.0 + 1e-9 or G.turn_rate_deg_s(pts) == 0.5
    gen = G.generate("t", n, shape, 1, spacing, (G.parse_turn("10:90"),), failures=())
    assert yaml.safe_load(gen.text)["formation"]["turns"][0]["rate_deg_s"] == G.turn_rate_deg_s(pts)
