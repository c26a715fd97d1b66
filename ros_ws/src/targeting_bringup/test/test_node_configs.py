"""The shipped parameter files: every node section's parameters are ones that node declares (a
misspelt parameter would be silently ignored by ROS), each config names the nodes it runs, and
the launcher's readiness follows the simulators' interface switches."""

import pathlib

import pytest
import yaml

from targeting_bringup import graph

CONFIG_DIR = pathlib.Path(__file__).resolve().parents[1] / "config"
CONFIGS = ("default.yaml", "bridged_sim.yaml", "hardware_lbr_plus.yaml")


def declared_parameters() -> dict[str, set[str]]:
    """The parameter names each node declares, from its module's Param tuples."""
    from calibration import calibration_node
    from igtl_bridge import igtl_server_node, igtl_tracker_node
    from lwr_sim import lwr_sim_node, ros_trajectory_server
    from registration import registration_node
    from robot_bridge import robot_bridge_node
    from targeting_bag import recorder_node
    from targeting_core import targeting_node
    from tracker_sim import tracker_sim_node
    from tracker_sim.scene import load_scene

    scene = load_scene()
    params = {
        "lwr_sim": lwr_sim_node.PARAMETERS + ros_trajectory_server.PARAMETERS,
        "tracker_sim": tracker_sim_node.tracker_parameters(scene.tracker) + tracker_sim_node.hand_parameters(scene),
        "robot_bridge": robot_bridge_node.PARAMETERS,
        "igtl_tracker": igtl_tracker_node.PARAMETERS,
        "igtl_server": igtl_server_node.PARAMETERS,
        "calibration": calibration_node.PARAMS,
        "registration": registration_node.PARAMS + (registration_node.TIP_PARAM,),
        "targeting": targeting_node.PARAMETERS,
        "recorder": recorder_node.PARAMETERS,
    }
    names = {node: {p.name for p in values} for node, values in params.items()}
    names["tracker_sim"].add("scene_file")
    return names


def flatten(section: dict, prefix: str = "") -> set[str]:
    """ROS's dotted names of a nested ``ros__parameters`` mapping."""
    names = set()
    for key, value in section.items():
        name = f"{prefix}{key}"
        names |= flatten(value, f"{name}.") if isinstance(value, dict) else {name}
    return names


def sections(name: str) -> dict:
    return yaml.safe_load((CONFIG_DIR / name).read_text())


@pytest.mark.parametrize("name", CONFIGS)
def test_every_parameter_is_declared_by_its_node(name):
    declared = declared_parameters()
    config = sections(name)
    nodes = graph.config_nodes(CONFIG_DIR / name)
    assert set(nodes) <= set(graph.NODES), nodes
    for node, section in config.items():
        if node == graph.BRINGUP_SECTION:
            continue
        assert node in declared, f"{name}: section {node!r} is no node of the graph"
        unknown = flatten(section["ros__parameters"]) - declared[node]
        assert not unknown, f"{name}: {node} declares no parameter(s) {sorted(unknown)}"
    missing = [n for n in nodes if n not in config]
    assert not missing, f"{name}: nodes run without a section: {missing}"


def test_default_config_runs_the_default_graph():
    assert graph.config_nodes(CONFIG_DIR / "default.yaml") == graph.DEFAULT_NODES


def test_bridged_sim_reaches_the_simulators_only_through_the_boundaries():
    config = sections("bridged_sim.yaml")
    nodes = set(graph.config_nodes(CONFIG_DIR / "bridged_sim.yaml"))
    assert {"lwr_sim", "tracker_sim", "robot_bridge", "igtl_tracker", "igtl_server", "targeting"} <= nodes
    assert config["lwr_sim"]["ros__parameters"]["serve_pose_interface"] is False
    sim = config["tracker_sim"]["ros__parameters"]
    assert sim["publish_topics"] is False
    assert sim["igtl_port"] == config["igtl_tracker"]["ros__parameters"]["port"] == 18944
    assert config["igtl_server"]["ros__parameters"]["port"] == 18945
    # Every other node's section is the default scene's.
    default = sections("default.yaml")
    for node, section in default.items():
        if node not in ("lwr_sim", "tracker_sim"):
            assert config[node] == section, node


def test_hardware_config_has_no_simulator_and_lbr_names():
    config = sections("hardware_lbr_plus.yaml")
    nodes = graph.config_nodes(CONFIG_DIR / "hardware_lbr_plus.yaml")
    assert "lwr_sim" not in nodes and "tracker_sim" not in nodes
    assert "lwr_sim" not in config and "tracker_sim" not in config
    arm = config["robot_bridge"]["ros__parameters"]
    assert arm["trajectory_action"] == "/lbr/joint_trajectory_controller/follow_joint_trajectory"
    assert arm["joint_names"] == [f"lbr_A{i}" for i in range(1, 8)]
    assert (arm["base_link"], arm["tip_link"]) == ("lbr_link_0", "lbr_link_ee")
    assert (arm["joint_states_topic"], arm["robot_description_topic"]) == ("/lbr/joint_states",
                                                                          "/lbr/robot_description")
    tracker = config["igtl_tracker"]["ros__parameters"]
    assert (tracker["host"], tracker["port"]) == ("127.0.0.1", 18944)


def test_switched_offers_follow_the_parameters():
    lwr = graph.NODES["lwr_sim"]
    topics, _, actions = lwr.offers({})
    assert "/lwr/tcp_pose" in topics and "/lwr/move_to_pose" in actions
    topics, _, actions = lwr.offers({"serve_pose_interface": False})
    assert "/lwr/tcp_pose" not in topics and "/lwr/move_to_pose" not in actions
    assert "/lwr/joint_trajectory_controller/follow_joint_trajectory" in actions
    assert graph.NODES["tracker_sim"].offers({"publish_topics": False})[0] == ()
    assert graph.NODES["tracker_sim"].offers({"publish_topics": True})[0] == ("/tracker/status",)


def test_graph_takes_its_nodes_and_their_parameters_from_the_config(tmp_path):
    bridged = graph.Graph(config=CONFIG_DIR / "bridged_sim.yaml", run_dir=tmp_path,
                          extra_params={"tracker_sim": {"igtl_port": 40001}})
    assert bridged.names[:4] == ["lwr_sim", "tracker_sim", "robot_bridge", "igtl_tracker"]
    assert bridged.names[-1] == "igtl_server"
    assert bridged.node_params("tracker_sim")["igtl_port"] == 40001
    assert bridged.node_params("tracker_sim")["publish_topics"] is False
    assert graph.Graph(run_dir=tmp_path).names == [n for n in graph.START_ORDER if n in graph.DEFAULT_NODES]
    explicit = graph.Graph(nodes=["lwr_sim"], config=CONFIG_DIR / "bridged_sim.yaml", run_dir=tmp_path)
    assert explicit.names == ["lwr_sim"]


def test_a_bad_node_list_is_refused_naming_it(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("bringup:\n  ros__parameters:\n    nodes: lwr_sim\n")
    with pytest.raises(ValueError, match="nodes must be a list of node names"):
        graph.Graph(config=bad, run_dir=tmp_path)
    bad.write_text("bringup:\n  ros__parameters:\n    nodes: [lwr_sim, robot]\n")
    with pytest.raises(ValueError, match=r"unknown node\(s\) \['robot'\]"):
        graph.Graph(config=bad, run_dir=tmp_path)
