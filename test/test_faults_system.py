"""Faults and disturbances through the distributed system: wind with a world failure equal to
``sim``, and the process faults (an agent killed, an agent hung) that ``fly`` causes."""

from __future__ import annotations

import json

import pytest
import yaml
from test_fly_system import assert_same_as_the_in_process_run, node_logs_are_clean, start_fly

from formation_core import scenario as S
from formation_core.dynamics import FAILURES
from formation_core.wind import WindConfig

# lockstep: its claims hold whatever the load (scripts/test runs it beside other tests)
pytestmark = [pytest.mark.system, pytest.mark.slow, pytest.mark.lockstep]


@pytest.mark.timeout(300)
def test_lockstep_with_wind_and_a_degraded_uav_equals_the_in_process_run(tmp_path):
    # gusts, a mean wind, a scaled command and a heading-rate bias: sim_world draws the same wind from the
    # same seed, and every monitor estimates the same wind from the broadcast
    fly, run_dir = start_fly(tmp_path, "--wind", "1,45,0.3,5", "--fail", "2@3:degraded:0.4", "--fail", "5@2:drift",
                             "--duration", "14", "--wind-compensation")
    assert fly.wait(timeout_s=240) == 0, fly.log_tail(40)
    node_logs_are_clean(run_dir)
    sc = S.load("paper").with_overrides(failures=[S.Failure(2, 3.0, "degraded", 0.4), S.Failure(5, 2.0, "drift")],
                                        duration_s=14.0, wind=WindConfig(1.0, 45.0, 0.3, 5.0),
                                        wind_compensation=True)
    got = assert_same_as_the_in_process_run(run_dir, sc, tmp_path / "batch")
    # the ground truth in the bag carries each failure's value
    assert {(f["uav"], f["kind"], f["value"]) for f in got["failures"]} == {
        (2, "degraded", 0.4), (5, "drift", FAILURES["drift"].default)}
    assert got["wind"]["speed_m_s"] == 1.0
    # the monitors, leaving out the air's displacement, isolate the degraded UAV and then the drifting one: a
    # heading-rate bias disobeys the recomputed command within seconds (a drift's bound is buffer_s + 22 s)
    assert [d["uav"] for d in got["detections"]] == [2, 5] and got["false_alarms"] == []
    assert 5.0 <= got["detections"][0]["delay_s"] <= 7.0 and got["detections"][1]["delay_s"] <= 27.0


@pytest.mark.timeout(300)
def test_the_conformance_method_in_wind_and_noise_equals_the_in_process_run(tmp_path):
    # every monitor recomputes each UAV's command from the broadcast, flies it from the fix 2 s ago, and
    # leaves out the air's displacement: the halved UAV 3 is the only one that disobeys
    fly, run_dir = start_fly(tmp_path, "--method", "conformance", "--wind", "2,45,0.5,5", "--wind-compensation",
                             "--noise", "0.1", "--fail", "3@2:degraded", "--duration", "10")
    assert fly.wait(timeout_s=240) == 0, fly.log_tail(40)
    node_logs_are_clean(run_dir)
    sc = S.load("paper").with_overrides(method="conformance", failures=[S.Failure(3, 2.0, "degraded")],
                                        noise_sigma_m=0.1, duration_s=10.0, wind=WindConfig(2.0, 45.0, 0.5, 5.0),
                                        wind_compensation=True)
    got = assert_same_as_the_in_process_run(run_dir, sc, tmp_path / "batch")
    assert [d["uav"] for d in got["detections"]] == [3] and got["false_alarms"] == []
    assert 5.0 <= got["detections"][0]["delay_s"] <= 7.0


@pytest.mark.timeout(300)
def test_a_sensor_bias_is_found_by_the_radio_ranges_and_the_lockstep_flight_equals_the_in_process_run(tmp_path):
    # the broadcast carries the biased fix and the ranges between the true positions; every monitor
    # estimates the fixes' offsets from them (formation_core.ranging) and all isolate UAV 4 at one step.  A round
    # of ranges every third step (ranging.period_s): the simulator measures those steps only, and every monitor
    # holds the last round's evidence in between (every other lockstep test has a round at every step)
    shipped = S.load("paper").path
    paper = yaml.safe_load(shipped.read_text())
    paper["ranging"]["period_s"] = 0.15
    paper["fdi"]["thresholds_file"] = str(shipped.parent / "paper.thresholds.yaml")
    path = tmp_path / "rounds.yaml"
    path.write_text(yaml.safe_dump(paper))
    fly, run_dir = start_fly(tmp_path, str(path), "--fail", "4@2:sensor_bias", "--noise", "0.1", "--duration", "10")
    assert fly.wait(timeout_s=240) == 0, fly.log_tail(40)
    node_logs_are_clean(run_dir)
    sc = S.load(path).with_overrides(failures=[S.Failure(4, 2.0, "sensor_bias")], noise_sigma_m=0.1,
                                     duration_s=10.0)
    assert sc.ranging_every == 3
    got = assert_same_as_the_in_process_run(run_dir, sc, tmp_path / "batch")
    # no index convicted it ("by" is empty): the ranging evidence did
    assert [(d["uav"], d["by"]) for d in got["detections"]] == [(4, [])] and got["false_alarms"] == []
    assert 5.0 <= got["detections"][0]["delay_s"] <= 7.0


@pytest.mark.timeout(300)
@pytest.mark.parametrize("kind", ["crash", "hang"])
def test_a_process_fault_isolates_its_uav_and_the_flight_goes_on(tmp_path, kind):
    fly, run_dir = start_fly(tmp_path, "--fail", f"3@3:{kind}", "--duration", "20")
    code = fly.wait(timeout_s=240)
    assert code == 0, fly.log_tail(40)  # a fault we caused is no node dying
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["completed"] and s["duration_s"] == 20.0  # the flight did not stall
    assert [d["uav"] for d in s["detections"]] == [3] and s["false_alarms"] == []
    assert s["formation_error_m"]["final"] < 1.0  # the others re-formed
    assert [(p["process"], p["kind"]) for p in s["shutdown"]["process_faults"]] == [("uav3/uav_agent", kind)]
    assert [(f["uav"], f["kind"]) for f in s["failures"]] == [(3, kind)]
    assert "uav3/uav_agent" not in s["shutdown"]["killed"]
    sim_log = (run_dir / "logs" / "sim_world.log").read_text()
    assert "uav3/uav_agent" in sim_log and "held at zero command" in sim_log


def _pod_process(params: str, pod: str) -> int:
    """The pid of the ``formation_pod`` of ``pod`` flying with the parameter file ``params``."""
    import os

    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            argv = open(f"/proc/{pid}/cmdline", "rb").read().split(b"\0")
        except OSError:
            continue
        words = [a.decode(errors="replace") for a in argv]
        if any(w.endswith("formation_pod") for w in words) and params in words and pod in words:
            return int(pid)
    raise AssertionError(f"no formation_pod of {pod} with {params} is running")


@pytest.mark.timeout(300)
def test_a_pod_killed_with_the_pod_transport_loses_its_uavs_and_the_others_isolate_them(tmp_path):
    # one message per pod and step: the simulator follows the liveliness of each pod's writer for every UAV that pod
    # answered for, so a pod killed is all its agents and monitors lost at once, as processes killed one by one are
    import os
    import signal
    import time

    if (os.cpu_count() or 1) < 2:
        pytest.skip("one core: one pod holds every UAV, and killing it leaves no monitor to isolate them")
    fly, run_dir = start_fly(tmp_path, "--layout", "pods", "--transport", "pod", "--fail", "none", "--duration", "40")
    sim_log = run_dir / "logs" / "sim_world.log"
    deadline = time.monotonic() + 120
    while not (sim_log.exists() and "participants ready" in sim_log.read_text(errors="replace")):
        assert time.monotonic() < deadline and fly.running, fly.log_tail(40)
        time.sleep(0.2)
    time.sleep(1.0)
    os.kill(_pod_process(str(run_dir / "params.yaml"), "pod1"), signal.SIGKILL)
    assert fly.wait(timeout_s=240) == 1, fly.log_tail(40)  # a node died: said so, after the results
    assert "error: node(s) died during the flight: pod_uav1_uav3_uav5 (exit -9)" in fly.log_text()
    s = json.loads((run_dir / "summary.json").read_text())
    lost = {1, 3, 5}  # pod1 of two: UAVs dealt round
    assert s["completed"] and {f["uav"] for f in s["failures"]} == lost
    assert {d["uav"] for d in s["detections"]} == lost and s["false_alarms"] == []
    final = {int(u): row for u, row in s["topology"][-1]["neighbors"].items()}
    assert set(final) == {2, 4, 6} and all(not lost & set(row) for row in final.values())
    text = sim_log.read_text(errors="replace")
    for u in sorted(lost):
        for node in (f"uav{u}/uav_agent", f"uav{u}/fdi_monitor"):
            assert f"{node} is gone (the liveliness of its writer lapsed" in text, node
