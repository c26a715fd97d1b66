"""The contract module against the interfaces it names, and the shared node glue."""

import importlib

import pytest
from rcl_interfaces.msg import ParameterType

from targeting_core import contract
from targeting_core.ros_node import Param, qos_profile, topic_qos
from targeting_interfaces.action import IterativeTargeting
from targeting_interfaces.msg import DrfStatus


def test_status_codes_are_the_action_result_constants():
    for status in contract.Status:
        assert getattr(IterativeTargeting.Result, status.name) == status.value
    assert contract.status_name(2) == "DIVERGED" and contract.status_name(99) == "99"


def test_law_codes_are_the_goal_constants():
    for law in contract.Law:
        assert getattr(IterativeTargeting.Goal, f"LAW_{law.name}") == law.value


def test_drf_visibility_codes_are_the_drf_status_constants():
    for visibility in contract.DrfVisibility:
        assert getattr(DrfStatus, visibility.name) == visibility.value


def test_every_contract_topic_type_is_installed_with_a_known_qos():
    for spec in contract.TOPICS:
        package, kind, name = spec.msgtype.split("/")
        assert kind == "msg" and hasattr(importlib.import_module(f"{package}.msg"), name), spec
        assert spec.qos in contract.QOS_KINDS
        assert topic_qos(spec.name) == qos_profile(spec.qos)
    assert len({spec.name for spec in contract.TOPICS}) == len(contract.TOPICS)
    with pytest.raises(ValueError, match="unknown QoS kind"):
        qos_profile("best_guess")


def test_params_declare_their_type_and_range():
    descriptor = Param("rate", 100.0, "frames [Hz]", 1.0, 400.0, read_only=True).descriptor()
    assert descriptor.type == ParameterType.PARAMETER_DOUBLE and descriptor.read_only
    assert descriptor.floating_point_range[0].from_value == 1.0
    assert Param("n", 5, "count", 1, 9).descriptor().integer_range[0].to_value == 9
    assert Param("axis", (1.0, 0.0, 0.0), "axis").descriptor().type == ParameterType.PARAMETER_DOUBLE_ARRAY
    # A scene file's 0 for a float parameter stays a float parameter.
    assert Param("noise_mm", 0, "noise", 0.0, 1.0).typed_default() == 0.0
    assert isinstance(Param("noise_mm", 0, "noise", 0.0, 1.0).typed_default(), float)
    with pytest.raises(ValueError, match="range"):
        Param("name", "x", "text", 0, 1).descriptor()
