"""The /targeting node refuses, at set time, parameter values a goal would fail on, naming the
parameter (node in this process, its real parameter service through a GraphClient)."""

import pytest

from targeting_core.contract import Status
from targeting_core.loop import TargetingAborted
from targeting_core.ros_client import GraphError
from targeting_core.targeting_node import TargetingNode, _injected_axis

pytestmark = pytest.mark.graph


@pytest.fixture
def targeting(ros):
    node = TargetingNode(context=ros.context)
    ros.add(node)
    yield node
    node.destroy_node()


@pytest.mark.parametrize("name, value, words", [
    ("tool_T_tip", [0.0, 0.0, 0.1, 0.0, 0.0, 0.0], "tool_T_tip"),
    ("tool_T_tip", [0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0], "tool_T_tip"),
    ("tool_drf_normal", [0.0, 0.0, 0.0], "tool_drf_normal"),
    ("injected_calibration_error_axis", [0.0, 0.0, 0.0], "injected_calibration_error_axis"),
    ("injected_calibration_error_axis", [1.0, 1.0], "injected_calibration_error_axis"),
    ("default_law", "bogus", "'paper', 'adaptive'"),
    ("stopping_rule", "never", "stopping_rule"),
])
def test_a_value_a_goal_would_fail_on_is_refused_at_set_time(ros, targeting, name, value, words):
    before = targeting.get_parameter(name).value
    with pytest.raises(GraphError, match=words):
        ros.client.set_parameters("targeting", {name: value})
    assert targeting.get_parameter(name).value == before


def test_good_values_are_taken(ros, targeting):
    ros.client.set_parameters("targeting", {"tool_T_tip": [0.0, 0.0, 0.15, 0.0, 0.0, 0.0, 1.0],
                                            "injected_calibration_error_axis": [0.0, 0.0, 2.0], "default_law": "paper"})
    assert targeting.get_parameter("default_law").value == "paper"
    assert list(targeting.get_parameter("tool_T_tip").value)[2] == 0.15


@pytest.mark.parametrize("axis", [[0.0, 0.0, 0.0], [1.0, 1.0], [float("nan"), 1.0, 0.0]])
def test_a_bad_injected_axis_is_an_invalid_goal(axis):
    with pytest.raises(TargetingAborted, match="injected_calibration_error_axis") as caught:
        _injected_axis(axis)
    assert caught.value.status == Status.INVALID_GOAL

