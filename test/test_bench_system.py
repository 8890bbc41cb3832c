"""``scripts/formation bench --quick``: it runs and writes every figure (never a timing assertion).

Two layouts and both executors (the uav layout is flown by test_fly_system), and the lockstep
skeleton in both layouts, with the graph before the positioning broadcast, and with one message per
pod and step, so it stays near a minute and a half.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = [pytest.mark.system, pytest.mark.slow]


@pytest.mark.timeout(300)
def test_the_quick_bench_measures_the_round_trip_the_sim_and_every_layout(tmp_path):
    out = tmp_path / "bench"
    proc = subprocess.run([sys.executable, "-m", "formation_tools.cli", "bench", "--quick", "--executors", "single",
                           "lean", "--layouts", "processes", "pods", "--out", str(out)],
                          capture_output=True, text=True, timeout=280)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    b = json.loads((out / "bench.json").read_text())
    assert b["nproc"] >= 1 and b["quick"] is True and b["date"]
    assert len(b["load_average"]["before"]) == 3 and len(b["load_average"]["after"]) == 3
    assert b["ping_pong_rtt_ms"]["round_trips"] == 100 and 0 < b["ping_pong_rtt_ms"]["median_ms"]
    cases = {c["case"]: c for c in b["cases"]}
    flights = {f"fly --layout {layout}, {executor} executor" for layout in ("processes", "pods")
               for executor in ("single", "lean")}
    skeletons = {"skeleton --layout processes, lean executor", "skeleton --layout pods, lean executor"}
    old_graph = "skeleton --layout processes, lean executor, monitors on every /uavN/odom (no broadcast)"
    batched = "skeleton --layout pods, lean executor, one message per pod and step (pod transport)"
    podded = "fly --layout pods, lean executor, one message per pod and step"
    assert set(cases) == {"sim (in-process)", old_graph, batched, podded} | flights | skeletons
    assert cases[podded]["transport"] == "pod" and cases[podded]["processes"] == cases[
        "fly --layout pods, lean executor"]["processes"]
    # one message per pod and step: each of the pods takes the broadcast and the other pods' index arrays, and
    # the simulator each pod's two answers, whatever the number of UAVs
    pods = cases[batched]["processes"] - 1
    assert pods == min(6, cases["fly --layout pods, lean executor"]["processes"] - 2)
    assert abs(cases[batched]["callbacks_per_step"] - (pods * pods + 2 * pods)) <= 0.5
    assert cases["fly --layout processes, single executor"]["processes"] == 14
    assert cases["skeleton --layout processes, lean executor"]["processes"] == 13
    # the positioning broadcast: each of the 6 monitors takes one message a step instead of 6 odometries
    saved = cases[old_graph]["callbacks_per_step"] - cases["skeleton --layout processes, lean executor"][
        "callbacks_per_step"]
    # (counted over the measured steps in every process, whose windows start and end a few callbacks apart)
    assert abs(saved - 6 * 5) <= 0.5, saved
    for name, c in cases.items():
        assert c["real_time_factor"] > 0, name
        if name.startswith(("fly", "skeleton")):
            assert 0 < c["ms_per_step"]["median"] <= c["ms_per_step"]["p95"]
            assert c["cpu_s_per_step"] > 0 and c["callbacks_per_step"] > 0 and c["peak_rss_mb_per_process"] > 0
            assert c["ratio_to_rtt"] > 0
    assert "| fly --layout pods, lean executor |" in proc.stdout and "ping_pong_rtt_ms" in proc.stdout
    assert "| skeleton --layout pods, lean executor |" in proc.stdout
