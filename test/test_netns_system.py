"""``fly --hosts netns``: the simulator and each UAV on a "host" of its own (Linux network namespaces on a
bridge, DDS over UDPv4 only), and a radio failure made real (``--cut-link``: the UAV's link set down).

Two short lockstep flights share the module: one equals ``sim`` within 1e-6 across the namespaces,
the other cuts UAV 3's link mid-flight (it is isolated like a lost agent and the others re-form).
Skipped, with the reason, where namespaces cannot be made (not root, no ``ip netns``).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from test_fly_system import assert_same_as_the_in_process_run

from formation_core import scenario as S
from formation_tools import netns
from formation_tools.processes import RosProcess

# lockstep: its claims hold whatever the load (scripts/test runs it beside other tests)
pytestmark = [pytest.mark.system, pytest.mark.slow, pytest.mark.lockstep]
WHY = netns.unavailable()
needs_netns = pytest.mark.skipif(WHY is not None, reason=f"network namespaces cannot be made here: {WHY}")
CUT_UAV, CUT_AT_S, CUT_DURATION_S = 3, 4.0, 18.0


def fly_netns(out: Path, *args: str) -> tuple[int, str, dict]:
    proc = RosProcess([sys.executable, "-m", "formation_tools.cli", "fly", "--hosts", "netns", *args, "--no-figures",
                       "--out", str(out)], out.parent / f"{out.name}.log").start()
    code = proc.wait(timeout_s=240)
    return code, proc.log_text(), json.loads((out / "summary.json").read_text())


def leftovers(tag: int) -> list[str]:
    ns = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    links = subprocess.run(["ip", "-o", "link", "show"], capture_output=True, text=True).stdout
    return ([line.split()[0] for line in ns.splitlines() if line.startswith(f"formation-{tag}-")]
            + [name for name in (f"fmbr{tag}", f"fmh{tag}") if f" {name}:" in links or f" {name}@" in links])


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    base = tmp_path_factory.mktemp("netns")
    same = fly_netns(base / "same", "--fail", "1@1", "--duration", "8")
    cut = fly_netns(base / "cut", "--fail", "none", "--duration", f"{CUT_DURATION_S:g}",
                    "--cut-link", f"{CUT_UAV}@{CUT_AT_S:g}")
    return base, same, cut


@needs_netns
def test_a_lockstep_flight_across_namespaces_equals_sim_and_leaves_nothing_behind(flights):
    base, (code, log, summary), _cut = flights
    assert code == 0, log[-3000:]
    hosts = summary["hosts"]
    assert hosts["kind"] == "netns" and hosts["transport"] == "UDPv4" and len(hosts["namespaces"]) == 7
    assert leftovers(hosts["tag"]) == []
    logs = base / "same" / "logs"
    for u in range(1, 7):  # each UAV's nodes ran in its own namespace
        assert "Traceback" not in (logs / f"uav{u}_uav_agent.log").read_text(errors="replace")
    sc = S.load("paper").with_overrides(failures=[S.Failure(1, 1.0, "stop")], duration_s=8.0)
    got = assert_same_as_the_in_process_run(base / "same", sc, base / "same-batch")
    assert [d["uav"] for d in got["detections"]] == [1]


@needs_netns
def test_a_cut_link_is_a_lost_uav_isolated_by_the_others_which_re_form(flights):
    base, _same, (code, log, s) = flights
    assert code == 0, log[-3000:]  # the flight did not hang, and nobody died: the cut UAV's nodes ran on
    cuts = s["hosts"]["cut_links"]
    assert [c["uav"] for c in cuts] == [CUT_UAV] and CUT_AT_S <= cuts[0]["cut_at_s"] < CUT_AT_S + 1.0
    assert f"uav{CUT_UAV}/uav_agent lost" in log and f"uav{CUT_UAV}/fdi_monitor lost" in log
    # the simulator held it at zero command from the step it was declared lost, as a lost agent
    assert [(f["uav"], f["kind"]) for f in s["failures"]] == [(CUT_UAV, "stop")]
    assert abs(s["failures"][0]["time_s"] - cuts[0]["cut_at_s"]) < 1.0
    assert [d["uav"] for d in s["detections"]] == [CUT_UAV] and s["false_alarms"] == []
    assert 5.0 <= s["detections"][0]["delay_s"] <= 7.0
    final = s["topology"][-1]["neighbors"]  # dropped from the graph: nobody hears it, it is no row
    assert str(CUT_UAV) not in final and all(CUT_UAV not in row for row in final.values())
    assert s["formation_error_m"]["final"] < 0.5 and s["completed"] is True
    assert leftovers(s["hosts"]["tag"]) == []


@needs_netns
def test_hosts_are_removed_on_an_interrupt_and_named_per_flight():
    a = netns.Hosts([1, 2])
    with pytest.raises(KeyboardInterrupt):
        with a:
            with netns.Hosts([1]) as b:  # a second flight at once: another tag, other names
                assert b.tag != a.tag and b.namespace(1) != a.namespace(1) and b.bridge != a.bridge
                # namespaces (the simulator's and one per UAV), the bridge, the launcher's veth, a veth per host
                assert len(a.leftovers()) == 3 + 2 + 3 and len(b.leftovers()) == 2 + 2 + 2
            assert b.leftovers() == []
            raise KeyboardInterrupt
    assert a.leftovers() == []


def test_without_root_fly_hosts_netns_says_so_and_exits_2(monkeypatch, capsys):
    from formation_tools import cli

    monkeypatch.setattr(netns.os, "geteuid", lambda: 1000)
    assert cli.main(["fly", "--hosts", "netns", "--duration", "1"]) == 2
    assert "--hosts netns needs root" in capsys.readouterr().err


@pytest.mark.parametrize("args, words", [
    (["--cut-link", "3@4"], "--cut-link sets a UAV's network link down, so it needs the UAVs on hosts of their own"),
    (["--hosts", "netns", "--cut-link", "9@4"], "--cut-link 9@4.uav: got 9"),
    (["--hosts", "netns", "--cut-link", "3"], "--cut-link 3: got '3'; allowed: UAV@TIME"),
    (["--hosts", "netns", "--layout", "pods"], "allowed with --hosts netns: --layout processes or uav"),
])
def test_bad_host_options_are_refused_before_anything_starts(args, words, capsys):
    from formation_tools import cli

    assert cli.main(["fly", *args, "--duration", "1"]) == 2
    assert words in capsys.readouterr().err


@needs_netns
def test_a_veth_left_by_an_earlier_flight_of_the_same_tag_is_swept():
    with netns.Hosts([1]) as first:
        tag = first.tag
    # the kernel frees a deleted namespace's veths later, and a killed launcher removes nothing: the
    # next flight to claim the tag finds its bridge-side veth still there
    subprocess.run(["ip", "link", "add", f"fm{tag}h1", "type", "veth", "peer", "name", f"fm{tag}h1p"], check=True)
    with netns.Hosts([1]) as again:
        assert again.tag == tag and len(again.leftovers()) == 2 + 2 + 2
    assert again.leftovers() == []
