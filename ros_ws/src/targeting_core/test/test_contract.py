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


def test_law_labels_and_codes_round_trip_and_refuse_the_rest():
    for law in contract.Law:
        assert contract.Law.from_label(law.label) is law
        assert contract.Law.from_code(int(law)) is law
    assert contract.LAW_LABELS == ("paper", "adaptive")
    with pytest.raises(ValueError, match="'paper', 'adaptive'"):
        contract.Law.from_label("default", allow_default=False)
    with pytest.raises(ValueError, match="LAW_DEFAULT=0, LAW_PAPER=1, LAW_ADAPTIVE=2"):
        contract.Law.from_code(7)
    with pytest.raises(ValueError, match="'Paper'"):
        contract.Law.from_label("Paper")


@pytest.mark.parametrize(("value", "default", "expected"), [(0.0, 0.95, 0.95), (0.0, 0.9, 0.9), (0.99, 0.9, 0.99),
                                                            (0.9999, 0.95, 0.9999)])
def test_a_zero_confidence_is_the_default_and_a_valid_one_is_kept(value, default, expected):
    assert contract.resolve_confidence(value, default) == expected


@pytest.mark.parametrize("value", [0.5, 0.3, 1.0, 0.99995, -0.9, float("nan"), float("inf")])
def test_a_confidence_outside_its_one_range_is_refused(value):
    low, high = contract.CONFIDENCE_RANGE
    with pytest.raises(ValueError, match=rf"confidence must be in \({low}, {high}\]"):
        contract.resolve_confidence(value)
    assert contract.confidence_problem(value)


def test_a_bad_default_confidence_is_refused_too():
    with pytest.raises(ValueError):
        contract.resolve_confidence(0.0, 0.5)
