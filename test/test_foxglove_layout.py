"""docs/foxglove_layout.json names only what the graph publishes: every topic it shows is a
topic of the contract (so the recorder has it), every plotted field is a field of that
topic's message, and the 3-D panel follows the tree's root."""

import json
import pathlib
import re

from targeting_core import contract

ROOT = pathlib.Path(__file__).resolve().parents[1]
LAYOUT = json.loads((ROOT / "docs" / "foxglove_layout.json").read_text())
MSG_DIR = ROOT / "ros_ws" / "src" / "targeting_interfaces" / "msg"


def test_topics_are_the_contracts_and_fields_exist():
    panels = LAYOUT["configById"]
    paths = [p["value"] for panel in panels.values() for p in panel.get("paths", [])]
    paths += [panel["xAxisPath"]["value"] for panel in panels.values() if "xAxisPath" in panel]
    paths += [panel["topicPath"] for panel in panels.values() if "topicPath" in panel]
    shown = [t for t in panels["3D!cell"]["topics"]] + [panels["3D!cell"]["layers"]["urdf"]["topic"]]
    assert paths and shown
    for path in paths:
        topic, _, field = path.partition(".")
        assert topic in contract.TOPICS_BY_NAME, path
        if field:
            package, _, name = contract.TOPICS_BY_NAME[topic].msgtype.split("/")
            assert package == "targeting_interfaces", path
            fields = {line.split()[1] for line in (MSG_DIR / f"{name}.msg").read_text().splitlines()
                      if re.match(r"^\s*[A-Za-z]", line) and len(line.split()) > 1}
            assert field in fields, path
    for topic in shown:
        assert topic in contract.TOPICS_BY_NAME, topic
    assert contract.MARKERS in shown and contract.ROBOT_DESCRIPTION in shown


def test_the_scene_follows_the_localizer():
    panel = LAYOUT["configById"]["3D!cell"]
    assert panel["followTf"] == contract.LOCALIZER
    assert {"3D!cell", "Plot!translation", "Plot!rotation"} <= set(json.dumps(LAYOUT["layout"]).split('"'))
