"""The text forms parameters carry, written and read back exactly (no rclpy.init needed)."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from formation_core.dynamics import FAILURE_KINDS, Failure
from formation_core.errors import ParameterError
from formation_core.reference import Turn
from formation_ros.params import format_failures, format_graph, format_turns, parse_failures, parse_graph, parse_turns

pytestmark = pytest.mark.unit
IDS = (1, 2, 3, 4, 5, 6)

# a scenario gives its turns in degrees (angle_deg, rate_deg_s): radians(deg) is what it holds
degrees = st.floats(min_value=-360, max_value=360).filter(lambda a: a != 0)
turns = st.builds(Turn, start_s=st.floats(min_value=0, max_value=1e4), angle_rad=degrees.map(math.radians),
                  rate_rad_s=st.floats(min_value=0.01, max_value=180).map(math.radians))


@given(st.lists(turns, max_size=4))
def test_turns_come_back_bit_for_bit(ts):
    # the nodes must fly the scenario's very turns: degrees in the file, radians exact after
    assert parse_turns(format_turns(ts)) == ts


def test_turns_are_written_in_the_shortest_degrees():
    assert format_turns([Turn(50.0, math.radians(90.0), math.radians(12.0))]) == "50.0 90.0 12.0"


@given(st.lists(st.builds(Failure, uav=st.sampled_from(IDS), time_s=st.floats(min_value=0, max_value=1e4),
                          kind=st.sampled_from(FAILURE_KINDS)), max_size=4))
def test_failures_come_back(fs):
    assert parse_failures(format_failures(fs), IDS) == fs


def test_graph_text_round_trip_and_a_missing_row_is_named():
    g = {1: [2, 3], 2: [1, 4], 3: [1, 6], 4: [2, 5], 5: [4, 6], 6: [3, 5]}
    assert parse_graph(format_graph(g), "graph", IDS) == g
    with pytest.raises(ParameterError, match="one row for each"):
        parse_graph("1:2 2:1", "graph", IDS)


def test_the_simulators_pods_are_ros_names_each_once():
    from formation_ros.params import parse_pods

    assert parse_pods("pod1 pod2") == ("pod1", "pod2") and parse_pods("") == ()
    for bad in ("pod1 pod1", "pod-1", "1pod"):
        with pytest.raises(ParameterError, match="parameter 'pods': got"):
            parse_pods(bad)
