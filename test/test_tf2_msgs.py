"""tf2_msgs as built here is the standard package: the RIHS01 type hash of TFMessage that the
installed type description carries and that the middleware announces for a publisher equals
the hash in the package README, and that hash is the standard one, computed independently by
rosbags from its own copy of the upstream jazzy definitions. A different hash would make
every real ROS 2 tool and Foxglove treat our /tf as a foreign type."""

import json
import pathlib
import re

import pytest
from rosbags.typesys import Stores, get_typestore

from targeting_core import contract

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = ROOT / "ros_ws" / "src" / "tf2_msgs" / "README.md"
TYPE_DESCRIPTION = ROOT / "ros_ws" / "install" / "tf2_msgs" / "share" / "tf2_msgs" / "msg" / "TFMessage.json"


def readme_hash(type_name: str) -> str:
    match = re.search(rf"^\| `{re.escape(type_name)}` \| (\S+) \|$", README.read_text(), re.MULTILINE)
    assert match, f"{README} has no hash row for {type_name}"
    return match.group(1)


def installed_hash(type_name: str) -> str:
    hashes = json.loads(TYPE_DESCRIPTION.read_text())["type_hashes"]
    return next(entry["hash_string"] for entry in hashes if entry["type_name"] == type_name)


def test_readme_states_the_standard_hash():
    standard = get_typestore(Stores.ROS2_JAZZY).hash_rihs01(contract.TF_MESSAGE)
    assert re.fullmatch(r"RIHS01_[0-9a-f]{64}", standard)
    assert readme_hash(contract.TF_MESSAGE) == standard


def test_installed_type_description_carries_it():
    assert installed_hash(contract.TF_MESSAGE) == readme_hash(contract.TF_MESSAGE)


def test_nested_types_are_the_standard_ones():
    store = get_typestore(Stores.ROS2_JAZZY)
    hashes = json.loads(TYPE_DESCRIPTION.read_text())["type_hashes"]
    assert len(hashes) > 1
    for entry in hashes:
        assert entry["hash_string"] == store.hash_rihs01(entry["type_name"]), entry["type_name"]


@pytest.mark.graph
def test_the_middleware_announces_it(ros):
    from tf2_msgs.msg import TFMessage

    node = ros.node("tf2_hash_probe")
    node.create_publisher(TFMessage, "/tf2_hash_probe", 1)
    info = ros.wait_until(lambda: node.get_publishers_info_by_topic("/tf2_hash_probe"), timeout=5.0)
    assert str(info[0].topic_type_hash) == readme_hash(contract.TF_MESSAGE)
