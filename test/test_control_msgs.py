"""control_msgs as built here is the standard package: its definitions are upstream's byte for
byte (the git blob ids in the README), and the RIHS01 type hashes that the installed type
descriptions carry equal the README's and an independent computation by rosbags over the same
text. A different hash would make a real joint_trajectory_controller, MoveIt or any ROS 2 tool
treat our FollowJointTrajectory as a foreign type."""

import hashlib
import json
import pathlib
import re

import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "ros_ws" / "src" / "control_msgs"
README = PACKAGE / "README.md"
SHARE = ROOT / "ros_ws" / "install" / "control_msgs" / "share" / "control_msgs"
ACTION = "control_msgs/action/FollowJointTrajectory"
FILES = ("msg/JointTolerance.msg", "msg/JointComponentTolerance.msg", "action/FollowJointTrajectory.action")
OWN_TYPES = ("control_msgs/msg/JointTolerance", "control_msgs/msg/JointComponentTolerance", ACTION,
             *(f"{ACTION}_{part}" for part in ("Goal", "Result", "Feedback")))


def readme_row(key: str) -> str:
    match = re.search(rf"^\| `{re.escape(key)}` \| (\S+) \|$", README.read_text(), re.MULTILINE)
    assert match, f"{README} has no row for {key}"
    return match.group(1)


def installed_hashes() -> dict[str, str]:
    hashes = {}
    for path in (SHARE / "action" / "FollowJointTrajectory.json", SHARE / "msg" / "JointTolerance.json",
                 SHARE / "msg" / "JointComponentTolerance.json"):
        hashes.update((e["type_name"], e["hash_string"]) for e in json.loads(path.read_text())["type_hashes"])
    return hashes


def independent_store():
    """rosbags' jazzy store plus control_msgs registered from the package's text, and the action's
    generated types (SendGoal, GetResult, FeedbackMessage and the services' Event types) spelled
    out as rosidl defines them for every action."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}

    def add(name: str, text: str, parse_as: str | None = None) -> None:
        parsed = get_types_from_msg(text, parse_as or name)  # parse_as: where relative names resolve
        types[name] = parsed[parse_as or name]

    for path in FILES[:2]:
        add(f"control_msgs/{path.removesuffix('.msg')}", (PACKAGE / path).read_text())
    parts = (PACKAGE / FILES[2]).read_text().split("\n---\n")
    assert len(parts) == 3
    for part, text in zip(("Goal", "Result", "Feedback"), parts, strict=True):
        add(f"{ACTION}_{part}", text, f"control_msgs/msg/FollowJointTrajectory_{part}")
    add(f"{ACTION}_SendGoal_Request", f"unique_identifier_msgs/UUID goal_id\n{ACTION}_Goal goal")
    add(f"{ACTION}_SendGoal_Response", "bool accepted\nbuiltin_interfaces/Time stamp")
    add(f"{ACTION}_GetResult_Request", "unique_identifier_msgs/UUID goal_id")
    add(f"{ACTION}_GetResult_Response", f"int8 status\n{ACTION}_Result result")
    add(f"{ACTION}_FeedbackMessage", f"unique_identifier_msgs/UUID goal_id\n{ACTION}_Feedback feedback")
    for srv in ("SendGoal", "GetResult"):
        add(f"{ACTION}_{srv}_Event", f"service_msgs/ServiceEventInfo info\n{ACTION}_{srv}_Request[<=1] request\n"
                                     f"{ACTION}_{srv}_Response[<=1] response")
        add(f"{ACTION}_{srv}", f"{ACTION}_{srv}_Request request_message\n{ACTION}_{srv}_Response response_message\n"
                               f"{ACTION}_{srv}_Event event_message")
    add(ACTION, f"{ACTION}_Goal goal\n{ACTION}_Result result\n{ACTION}_Feedback feedback\n"
                f"{ACTION}_SendGoal send_goal_service\n{ACTION}_GetResult get_result_service\n"
                f"{ACTION}_FeedbackMessage feedback_message")
    # rosidl reads a .msg `char` as uint8; rosbags' copy of ServiceEventInfo keeps `char[16]` and
    # so hashes it differently: register it as rosidl reads it.
    del store.fielddefs["service_msgs/msg/ServiceEventInfo"]
    add("service_msgs/msg/ServiceEventInfo",
        "uint8 event_type\nbuiltin_interfaces/Time stamp\nuint8[16] client_gid\nint64 sequence_number")
    store.register(types)
    return store


@pytest.mark.parametrize("path", FILES)
def test_definitions_are_upstreams_byte_for_byte(path):
    data = (PACKAGE / path).read_bytes()
    blob = hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest()
    assert blob == readme_row(path)


def test_readme_states_the_installed_hashes():
    installed = installed_hashes()
    for type_name in OWN_TYPES:
        assert re.fullmatch(r"RIHS01_[0-9a-f]{64}", readme_row(type_name))
        assert installed[type_name] == readme_row(type_name), type_name


def test_every_hash_equals_the_independent_computation():
    store = independent_store()
    installed = installed_hashes()
    assert len(installed) > 20
    for type_name, hash_string in installed.items():
        assert store.hash_rihs01(type_name) == hash_string, type_name


def test_the_nested_standard_types_are_rosbags_own():
    store = get_typestore(Stores.ROS2_JAZZY)
    nested = [name for name in installed_hashes() if name.split("/")[0] in ("trajectory_msgs", "std_msgs")]
    assert "trajectory_msgs/msg/JointTrajectoryPoint" in nested
    for type_name in nested:
        assert store.hash_rihs01(type_name) == installed_hashes()[type_name], type_name


@pytest.mark.graph
def test_the_middleware_announces_it(ros):
    from control_msgs.action import FollowJointTrajectory
    from rclpy.action import ActionServer

    node = ros.node("control_msgs_hash_probe")
    ActionServer(node, FollowJointTrajectory, "/control_msgs_hash_probe", lambda handle: None)
    topic = "/control_msgs_hash_probe/_action/feedback"
    info = ros.wait_until(lambda: node.get_publishers_info_by_topic(topic), timeout=5.0)
    assert str(info[0].topic_type_hash) == installed_hashes()[f"{ACTION}_FeedbackMessage"]
