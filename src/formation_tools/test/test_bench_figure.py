"""``bench --uavs`` draws its curve (formation_tools.figures.scale_curve)."""

import matplotlib.image as mpimg
import pytest

from formation_tools.figures import scale_curve, scale_labels

pytestmark = pytest.mark.unit


def _case(n: int, fly_ms: float, sim_ms: float) -> dict:
    return {"uavs": n, "dt_s": 0.05, "fly_ms_per_step": {"median": fly_ms, "p95": 1.3 * fly_ms},
            "fly_real_time_factor": round(50.0 / fly_ms, 2), "sim_ms_per_step": sim_ms,
            "rss_mb_per_uav": 160.0 + n, "rss_mb_sim_world": 90.0 + 2 * n}


def test_the_scale_curve_is_drawn_from_the_cases_in_any_order(tmp_path):
    result = {"date": "2026-12-17", "nproc": 2, "scale": [_case(25, 227.0, 9.1), _case(6, 28.5, 2.1),
                                                          _case(12, 90.0, 3.7)]}
    out = scale_curve(result, tmp_path / "deep" / "scale.png")
    image = mpimg.imread(out)
    assert image.shape[:2] == (462, 1210)  # 11 x 4.2 in at 110 dpi
    assert image[..., :3].std() > 0.05  # something is drawn on the white


def test_no_cases_is_refused_with_the_reason(tmp_path):
    with pytest.raises(ValueError, match="no cases"):
        scale_curve({"date": "d", "nproc": 2, "scale": []}, tmp_path / "scale.png")


def test_the_curve_names_the_layout_its_flights_flew_in():
    assert scale_labels("pods")[0] == "fly, lockstep, pods: one process per core (median, bar to p95)"
    assert scale_labels("processes")[0].startswith("fly, lockstep, one process per node")
    assert scale_labels("pods")[1] == "per UAV (its share of its pod)"
    assert "layout mystery" in scale_labels("mystery")[0]
