"""Any single UAV failing at any time, in a turn included, is isolated correctly (the default method)."""

import pytest

from formation_core import scenario as S
from formation_core.wind import parse_spec
from formation_tools import evaluate

pytestmark = pytest.mark.slow
# Straight flight, the start, middle and end of a turn and the settling after it, for every UAV.
TIMES = [20.0, 50.0, 52.0, 55.0, 57.5, 61.0, 111.0, 116.0, 173.0]


# With 0.1 m of position noise, the harder case, in still air and in a moderate gusty wind (2 m/s towards
# 45 deg, gusts of 0.5 m/s, tau 5 s, the monitors compensating it); the whole grid of every kind is in the
# tables `scripts/formation evaluate` prints (README, "Detection by failure kind"), not repeated here for time.
# A freeze is judged from when it shows (evaluate.manifest_time): in straight flight or the steady part of
# a turn the frozen command is the healthy one, and no monitor can tell the UAV from a healthy one.
# The cases are forked from one flight (evaluate.grid): about a minute each on two cores.
@pytest.mark.timeout(600)
@pytest.mark.parametrize("kind, noise, wind", [("stop", 0.1, "none"), ("freeze", 0.0, "none"),
                                               ("stop", 0.1, "2,45,0.5,5")])
def test_every_single_failure_on_the_grid_is_isolated_in_time_and_nothing_else(kind, noise, wind):
    sc = S.load("paper").with_overrides(noise_sigma_m=noise, wind=parse_spec(wind), wind_compensation=wind != "none")
    cases = evaluate.grid(sc, TIMES, workers=2, kinds=(kind,))
    bad = [(c.uav, c.time_s, c.outcome(sc.fdi.buffer_s), c.isolated) for c in cases
           if c.outcome(sc.fdi.buffer_s) != "correct"]
    assert bad == []
    assert sum(c.uav is not None for c in cases) == len(TIMES) * 6
