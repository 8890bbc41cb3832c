"""Several failures, and noise beyond the calibration, flown in-process (the detector of docs/design.md)."""

import pytest

from formation_core import batch
from formation_core import scenario as S
from formation_core.dynamics import Failure
from formation_core.fdi.indices import index_sets
from formation_core.graph import stability

pytestmark = pytest.mark.slow

# In the first turn (50 to 61 s), and in straight flight at 20 s (the paper's failures are at 85 s, also in straight
# flight, after the turn: they were flown there once, 65 s more of shared prefix in each of ten cases)
SEVERAL = [((2, 52.0), (6, 52.0)), ((1, 20.0), (5, 20.0)), ((1, 20.0), (2, 20.0)), ((1, 20.0), (2, 22.0)),
           ((3, 52.0), (6, 54.0)), ((1, 20.0), (4, 21.0), (6, 22.0)), ((1, 20.0), (2, 21.0), (3, 22.0))]


def _shares(sets, a, b):
    return any(a in s and b in s for s in sets.values())


@pytest.mark.parametrize("method", ["conformance", "residual"])  # both local (fdi.local, the default)
@pytest.mark.parametrize("failures", SEVERAL, ids=lambda fs: ",".join(f"{u}@{t:g}" for u, t in fs))
def test_several_failures_are_each_isolated_within_their_floor_and_nothing_else(failures, method):
    sc = S.load("paper").with_overrides(method=method)
    buffer = sc.fdi.buffer_s
    sets = index_sets(sc.receive_from)
    last = max(t for _, t in failures)
    rec = batch.run(sc.with_overrides(failures=[Failure(u, t) for u, t in failures], duration_s=last + 2 * buffer + 6))
    onset = dict(failures)
    isolated = {i.failed: i.time_s for i in rec.isolations}
    assert set(isolated) == set(onset)  # every failed UAV, and no other
    for u, t in failures:
        shares = any(_shares(sets, u, v) for v in onset if v != u)
        floor = (2 * buffer if shares else buffer) + 2.0
        assert isolated[u] - t <= floor + 1e-9, (u, isolated[u] - t, floor)


@pytest.fixture(scope="module")
def noisy():
    """A failure-free flight through the first turn with ten times the calibrated position noise."""
    sc = S.load("paper").with_overrides(failures=[], duration_s=75.0, noise_sigma_m=1.0)
    return sc, batch.run(sc)


def test_ten_times_the_calibrated_noise_is_measured_warned_and_isolates_nobody(noisy):
    sc, rec = noisy
    assert rec.isolations == []
    assert rec.noise["exceeded"]
    assert rec.noise["estimated_sigma_m"] == pytest.approx(sc.noise_sigma_m, rel=0.2)
    assert rec.noise["floor_m"] > sc.fdi.thresholds.floor_m
    assert any("exceeds the calibrated" in n for n in rec.notes)


def test_the_calibrated_noise_is_not_warned_about():
    sc = S.load("paper").with_overrides(failures=[], duration_s=30.0, noise_sigma_m=0.1)
    rec = batch.run(sc)
    assert rec.isolations == [] and not rec.noise["exceeded"] and rec.notes == []


def test_isolations_stop_before_the_formation_has_fewer_than_min_survivors():
    sc = S.load("paper")
    fails = [Failure(u, 52.0) for u in (1, 2, 4, 6)]  # four of six: only three can go with min_survivors 3
    rec = batch.run(sc.with_overrides(failures=fails, duration_s=80.0))
    left = len(sc.ids) - len(rec.isolations)
    assert left >= sc.fdi.min_survivors
    assert all(tc.report.stable for tc in rec.topology)
    assert any("isolation refused" in n for n in rec.notes)
    assert not stability({}, [], sc.gains.alpha, sc.gains.beta, sc.gains.gamma).stable
