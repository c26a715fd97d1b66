"""docker/: the Dockerfile lints clean and stays a thin wrapper around make setup; the compose
file runs one container per node of the graph. (No Docker engine runs on the development
machines, so images are not built here.)"""

import pathlib
import shutil
import subprocess

import pytest
import yaml

from targeting_bringup.graph import BRINGUP_SECTION, DEFAULT_NODES, NODES

DOCKER = pathlib.Path(__file__).resolve().parents[1] / "docker"


def test_dockerfile_passes_hadolint():
    hadolint = shutil.which("hadolint")
    assert hadolint, "hadolint is pinned in requirements.txt: run make setup"
    out = subprocess.run([hadolint, str(DOCKER / "Dockerfile")], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def test_dockerfile_builds_with_make_setup_on_plain_ubuntu():
    text = (DOCKER / "Dockerfile").read_text()
    assert "FROM ubuntu:24.04" in text
    assert "make setup" in text
    # No ROS apt repository and no apt ROS packages: ROS comes from the pinned wheels.
    assert "packages.ros.org" not in text and "ros-jazzy-" not in text


def test_compose_runs_every_node_in_its_own_container():
    compose = yaml.safe_load((DOCKER / "compose.yaml").read_text())
    services = compose["services"]
    assert set(services) == set(DEFAULT_NODES) | {"recorder"}  # the default graph, recorded
    for name, service in services.items():
        spec = NODES[name]
        assert service["command"][:2] == [spec.package, spec.executable], name
        assert service["networks"] == ["cell"]
    assert any("/bags" in v for v in services["recorder"]["volumes"])


BRINGUP_CONFIGS = sorted(p for p in (DOCKER.parent / "ros_ws/src/targeting_bringup/config").glob("*.yaml")
                         if not p.name.endswith("_plan.yaml"))
"""Parameter files of scripts/bringup (the surgical plans beside them are checked by test_seeg_plan)."""


@pytest.mark.parametrize("config", BRINGUP_CONFIGS)
def test_bringup_configs_name_only_known_nodes(config):
    sections = yaml.safe_load(config.read_text())
    assert set(sections) - {BRINGUP_SECTION} <= set(NODES), config
