"""``bench --uavs`` draws its curve (formation_tools.figures.scale_curve)."""

import matplotlib.image as mpimg
import pytest

from formation_tools.figures import scale_curve, scale_labels

pytestmark = pytest.mark.unit


def _case(n: int, fly_ms: float, sim_ms: float) -> dict:
    return {"uavs": n, "dt_s": 0.05, "fly_ms_per_step": {"median": fly_ms, "p95": 1.3 * fly_ms},
            "fly_real_time_factor": round(50.0 / fly_ms, 2), "sim_ms_per_step": sim_ms,
            "rss_mb_per_uav": 160.0 + n, "rss_mb_sim_world": 90.0 + 2 * n,
            "skeleton_ms_per_step": {"median": fly_ms / 3, "p95": fly_ms / 2}, "skeleton_cpu_s_per_step": 0.01,
            "pod_transport_skeleton_ms_per_step": {"median": fly_ms / 10, "p95": fly_ms / 8},
            "pod_transport_skeleton_cpu_s_per_step": 0.002,
            "pod_transport_fly_ms_per_step": {"median": fly_ms / 3, "p95": fly_ms / 2},
            "pod_transport_fly_real_time_factor": round(150.0 / fly_ms, 2), "pod_transport_fly_cpu_s_per_step": 0.05}


def test_the_scale_curve_is_drawn_from_the_cases_in_any_order(tmp_path):
    result = {"date": "2026-12-17", "nproc": 2, "scale": [_case(25, 227.0, 9.1), _case(6, 28.5, 2.1),
                                                          _case(12, 90.0, 3.7)]}
    out = scale_curve(result, tmp_path / "deep" / "scale.png")
    image = mpimg.imread(out)
    assert image.shape[:2] == (462, 1210)  # 11 x 4.2 in at 110 dpi
    assert image[..., :3].std() > 0.05  # something is drawn on the white


def test_the_scale_table_has_the_skeleton_beside_the_flight_and_a_case_without_it_still_prints():
    from formation_tools.bench import scale_table

    old = _case(12, 90.0, 3.7)
    del old["skeleton_ms_per_step"], old["skeleton_cpu_s_per_step"], old["pod_transport_skeleton_ms_per_step"]
    del old["pod_transport_fly_ms_per_step"], old["pod_transport_fly_real_time_factor"]
    cases = [{**c, "processes": 3, "sim_real_time_factor": 10, "fly_cpu_s_per_step": 0.1, "callbacks_per_step": 9}
             for c in (_case(6, 30.0, 2.1), old)]
    table = scale_table({"date": "2026-12-18", "machine": "x86_64", "nproc": 2, "duration_s": 10.0, "scale": cases,
                         "load_average": {"before": [0, 0, 0], "after": [0, 0, 0]}}).splitlines()
    header = [h.strip() for h in table[2].strip("|").split("|")]
    rows = [[v.strip() for v in line.strip("|").split("|")] for line in table[4:]]
    assert all(len(r) == len(header) for r in rows)
    frame = header.index("skeleton ms/step median")
    assert rows[0][frame] == "10.0" and rows[1][frame] == ""
    batched = header.index("skeleton, one message per pod, ms/step median")
    assert rows[0][batched] == "3.0" and rows[1][batched] == ""
    podded = header.index("fly, one message per pod, ms/step median")
    assert rows[0][podded] == "10.0" and rows[0][podded + 1] == "5.00" and rows[1][podded] == rows[1][podded + 1] == ""


def test_no_cases_is_refused_with_the_reason(tmp_path):
    with pytest.raises(ValueError, match="no cases"):
        scale_curve({"date": "d", "nproc": 2, "scale": []}, tmp_path / "scale.png")


def test_the_curve_names_the_layout_its_flights_flew_in():
    assert scale_labels("pods")[0] == "fly, lockstep, pods: one process per core (median, bar to p95)"
    assert scale_labels("processes")[0].startswith("fly, lockstep, one process per node")
    assert scale_labels("pods")[1] == "per UAV (its share of its pod)"
    assert "layout mystery" in scale_labels("mystery")[0]


def test_the_index_figure_of_a_large_formation_shows_the_failed_the_isolated_and_the_nearest_to_a_threshold():
    from pathlib import Path

    import matplotlib.pyplot as plt
    import numpy as np

    from formation_tools.figures import INDEX_PANELS, Run, index_uavs, indices

    n, t = 30, np.linspace(0.0, 10.0, 21)
    thr = np.full_like(t, 0.3)
    # UAV u's own index peaks at u / 100 of its threshold; UAV 7 failed and was isolated (by the monitors of UAVs 3
    # and 7), UAV 9 falsely
    fdi = {(u, str(u)): (t, thr * u / 100.0 * np.sin(t) ** 2, thr, np.zeros_like(t)) for u in range(1, n + 1)}
    summary = {"scenario": "s", "fdi": True, "method": "conformance", "failures": [{"uav": 7, "time_s": 2.0}],
               "detections": [{"uav": 7, "time_s": 7.0, "delay_s": 5.0, "by": [3, 7]}],
               "false_alarms": [{"uav": 9, "time_s": 8.0}]}
    run = Run(path=Path("."), summary=summary, t=t, ids=list(range(1, n + 1)), states=np.zeros((len(t), n, 5)),
              fdi=fdi)
    shown = index_uavs(run)
    # the two events, UAV 7's other judge, then the nine indices nearest their thresholds, in id order
    assert shown == [3, 7, 9, *range(n - INDEX_PANELS + 4, n + 1)]
    fig = plt.figure()
    axes = indices(fig, run)
    assert [ax.get_title() for ax in axes] == [f"UAV {u}" for u in shown]
    assert f"{INDEX_PANELS} of {n}" in fig.texts[0].get_text()
    plt.close(fig)
    small = Run(path=Path("."), summary=summary, t=t, ids=list(range(1, 7)), states=np.zeros((len(t), 6, 5)),
                fdi={k: v for k, v in fdi.items() if k[0] <= 6})
    assert index_uavs(small) == [1, 2, 3, 4, 5, 6]  # a formation that fits: every UAV
