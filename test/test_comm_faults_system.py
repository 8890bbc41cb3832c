"""Communication faults and a graceful leave on the real system (lockstep, real DDS).

One short flight of the paper scenario with delay and loss on every neighbour link, UAV 3's radio
lost, UAV 2's fix offset (a sensor_bias, found by the radio ranges) and UAV 5 leaving, in a gusty wind
with 0.1 m of position noise, flown twice: both flights equal the in-process run within 1e-6 (the link
model is emulated at the receiving agent, the silence is known from the broadcast of its step), and
their states.csv and fdi.csv are byte-identical (the losses are seeded per link).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_fly_system import node_logs_are_clean, read_states, start_fly

from formation_core import batch
from formation_core import scenario as S
from formation_core.leave import Leave
from formation_core.wind import parse_spec
from formation_tools import results

# lockstep: its claims hold whatever the load (scripts/test runs it beside other tests)
pytestmark = [pytest.mark.system, pytest.mark.slow, pytest.mark.lockstep]
DURATION, DELAY, LOSS = 9.0, 1, 0.05
WIND = "2,45,0.5,5"
ARGS = ["--fail", "3@4:radio_loss", "--fail", "2@2:sensor_bias", "--leave", "5@7.5", "--delay", str(DELAY),
        "--loss", str(LOSS), "--wind", WIND, "--wind-compensation", "--noise", "0.1", "--duration", str(DURATION)]


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    """Two lockstep flights and the in-process run of the same scenario: their run folders."""
    out = []
    for name in ("a", "b"):
        tmp = tmp_path_factory.mktemp(f"fly-{name}")
        fly, run_dir = start_fly(tmp, *ARGS)
        assert fly.wait(timeout_s=240) == 0, fly.log_tail(40)
        out.append(run_dir)
    paper = S.load("paper")
    fails = [S.parse_fail_option(f, paper.ids) for f in ("3@4:radio_loss", "2@2:sensor_bias")]
    sc = paper.with_overrides(failures=fails,
                              leaves=[Leave(5, 7.5)], delay_steps=DELAY, loss=LOSS, duration_s=DURATION,
                              wind=parse_spec(WIND), wind_compensation=True, noise_sigma_m=0.1)
    ref = tmp_path_factory.mktemp("sim") / "run"
    results.write_run(ref, batch.run(sc))
    return out[0], out[1], ref, sc


@pytest.mark.timeout(400)
def test_the_lockstep_flight_equals_the_in_process_run(flights):
    run_dir, _, ref_dir, sc = flights
    node_logs_are_clean(run_dir)
    got, expected = (json.loads((d / "summary.json").read_text()) for d in (run_dir, ref_dir))
    for key in ("failures", "detections", "false_alarms", "missed", "index_sets", "leaves", "links"):
        assert got[key] == expected[key], key
    assert [t["neighbors"] for t in got["topology"]] == [t["neighbors"] for t in expected["topology"]]
    a, b = read_states(run_dir / "states.csv"), read_states(ref_dir / "states.csv")
    assert len(a["t"]) == len(b["t"]) == 6 * (sc.n_steps + 1)
    for col in ("t", "uav", "x", "y", "v", "omega", "v_c", "omega_c"):
        assert np.array_equal(np.isnan(a[col]), np.isnan(b[col])), col  # the silent agent sent nothing
        assert np.nanmax(np.abs(a[col] - b[col])) <= 1e-6, col
    dpsi = (a["psi"] - b["psi"] + np.pi) % (2 * np.pi) - np.pi
    assert np.max(np.abs(dpsi)) <= 1e-6


@pytest.mark.timeout(400)
def test_two_flights_are_byte_identical(flights):
    a, b, _, _ = flights
    for name in ("states.csv", "fdi.csv"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


@pytest.mark.timeout(400)
def test_the_silent_uav_is_isolated_the_leaver_removed_and_the_losses_counted(flights):
    run_dir, _, _, sc = flights
    s = json.loads((run_dir / "summary.json").read_text())
    assert [d["uav"] for d in s["detections"]] == [3, 2] and s["false_alarms"] == []
    assert 0 < s["detections"][0]["delay_s"] <= sc.fdi.silence_s + sc.dt_s
    assert sc.fdi.buffer_s <= s["detections"][1]["delay_s"] <= sc.fdi.buffer_s + 2.0  # the ranges, in the wind
    assert s["leaves"] == [{"uav": 5, "time_s": 7.5}]
    final = s["topology"][-1]["neighbors"]
    assert all(str(u) not in final and all(u not in r for r in final.values()) for u in (2, 3, 5))
    counts = s["links"]["counts"]
    assert sum(c["lost"] for c in counts.values()) > 0
    assert counts["3"]["lost"] + counts["3"]["delivered"] > 0  # UAV 3's agent ran until its radio was lost
    assert all(c["silent"] > 0 for u, c in counts.items() if u in ("1", "6"))  # 3's neighbours held its sample
