"""How fly deals nodes into processes, and names them."""

import pytest

from formation_tools.fly import pod_name, pods

pytestmark = pytest.mark.unit


def test_pods_hold_whole_uavs_and_as_many_as_the_cores():
    groups = pods(list(range(1, 101)), "pods", 2)
    assert len(groups) == 2
    assert sorted(u for g in groups for _k, u in g) == sorted(2 * list(range(1, 101)))
    assert all({k for k, x in g if x == u} == {"uav_agent", "fdi_monitor"} for g in groups for _k, u in g)


def test_a_pod_of_many_uavs_has_a_name_a_file_can_carry():
    assert pod_name([1, 3, 5]) == "pod_uav1_uav3_uav5"
    many = pod_name(list(range(1, 100, 2)))
    assert many == "pod_uav1_to_uav99_50uavs" and len(f"{many}.log") < 255
