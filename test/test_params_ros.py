"""Parameters both ways: a scenario written as a parameter file and declared back by real rclpy nodes
(in this process, on a private Context) gives the scenario's values; a mismatch is named."""

from __future__ import annotations

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node

from formation_core import scenario as S
from formation_core.errors import ParameterError
from formation_ros import names
from formation_ros.params import declare_agent, declare_monitor, declare_sim, parameter_file, write_parameter_file

pytestmark = pytest.mark.system


@pytest.fixture
def node_from_file(tmp_path):
    made = []

    def make(sc, name: str, namespace: str = "/", extra=()):
        path = write_parameter_file(tmp_path / "params.yaml", parameter_file(sc, "lockstep", sc.thresholds_path))
        ctx = Context()
        rclpy.init(context=ctx, args=["--ros-args", "--params-file", str(path), *extra])
        node = Node(name, namespace=namespace, context=ctx)
        made.append((node, ctx))
        return node

    yield make
    for node, ctx in made:
        node.destroy_node()
        ctx.try_shutdown()


def assert_same_formation(p, sc) -> None:
    assert p.ids == sc.ids and p.dt_s == sc.dt_s and p.substeps == sc.substeps and p.mode == "lockstep"
    assert p.gains == sc.gains and p.vehicle == sc.vehicle
    ref = sc.reference()
    for t in (0.0, 52.5, 140.0):
        a, b = p.reference.sample(t), ref.sample(t)
        np.testing.assert_array_equal(a.slots, b.slots)
        np.testing.assert_array_equal(a.centre, b.centre)


def test_a_scenario_comes_back_from_the_parameter_file_in_every_node(node_from_file):
    from formation_core.wind import WindConfig

    sc = S.load("paper").with_overrides(failures=[S.Failure(3, 62.5, "freeze"), S.Failure(5, 135.0, "stop"),
                                                  S.Failure(2, 70.0, "drift", 0.03), S.Failure(4, 80.0, "crash")],
                                        noise_sigma_m=0.1, seed=7, wind=WindConfig(1.5, 30.0, 0.4, 4.0),
                                        wind_compensation=True)
    sim = declare_sim(node_from_file(sc, names.SIM_NODE))
    assert_same_formation(sim.formation, sc)
    assert sim.failures == sc.failures and sim.duration_s == sc.duration_s
    assert (sim.noise_sigma_m, sim.seed) == (0.1, 7)
    assert sim.wind == WindConfig(1.5, 30.0, 0.4, 4.0, seed=sc.wind_seed)
    np.testing.assert_array_equal(np.array(sim.initial_states).reshape(-1, 5), sc.initial_states())

    mon = declare_monitor(node_from_file(sc, names.MONITOR_NODE, names.namespace(2)))
    assert_same_formation(mon.formation, sc)
    assert mon.uav == 2 and mon.graph == {u: list(v) for u, v in sc.receive_from.items()}
    assert (mon.fdi.enabled, mon.fdi.method, mon.fdi.buffer_s, mon.fdi.detect_range_m) == \
           (sc.fdi.enabled, sc.fdi.method, sc.fdi.buffer_s, sc.fdi.detect_range_m)
    assert mon.fdi.thresholds == sc.fdi.thresholds and mon.fdi.wind_compensation is True

    agent = declare_agent(node_from_file(sc, names.AGENT_NODE, names.namespace(5)))
    assert_same_formation(agent.formation, sc)
    assert agent.uav == 5 and agent.receive_from == tuple(sc.receive_from[5])


def test_a_node_whose_namespace_is_not_its_uav_is_refused_with_the_fix(node_from_file):
    sc = S.load("paper")
    node = node_from_file(sc, names.AGENT_NODE, names.namespace(2), extra=["-p", "uav_id:=3"])
    with pytest.raises(ParameterError, match=r"namespace '/uav2'.*-r __ns:=/uav3"):
        declare_agent(node)


def test_a_bad_failure_entry_is_named(node_from_file):
    sc = S.load("paper")
    node = node_from_file(sc, names.SIM_NODE, extra=["-p", "failures:=1@85:stop 2@soon"])
    with pytest.raises(ParameterError, match=r"parameter 'failures'.*'2@soon'.*UAV@TIME"):
        declare_sim(node)
