"""A launcher killed outright (SIGKILL: no cleanup runs) takes its nodes with it: each node gets
SIGTERM from the kernel when its launcher dies (targeting_bringup.graph's death signal). Before,
a killed ``make bench`` left its graph running on, a core busy for an hour."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest

from graph_harness import REPO_ROOT, wait_until

pytestmark = pytest.mark.graph

LAUNCHER = """
import pathlib, sys, time
from targeting_bringup.graph import Graph
graph = Graph(nodes=("lwr_sim",), run_dir=pathlib.Path(sys.argv[1]), log=lambda _m: None)
graph.start(timeout=60.0)
print(graph.processes["lwr_sim"].pid, flush=True)
time.sleep(600)
"""


def _alive(pid: int) -> bool:
    try:
        state = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


def test_nodes_end_when_their_launcher_is_killed(ros_domain, tmp_path):
    launcher = subprocess.Popen([str(REPO_ROOT / "scripts" / "ros"), sys.executable, "-c", LAUNCHER, str(tmp_path)],
                                stdout=subprocess.PIPE, text=True, env=dict(os.environ))
    try:
        node_pid = int(launcher.stdout.readline())
        assert _alive(node_pid)
        launcher.send_signal(signal.SIGKILL)
        launcher.wait(timeout=10.0)
        wait_until(lambda: not _alive(node_pid), 15.0, "the orphaned node to end")
    finally:
        launcher.kill()
        launcher.wait(timeout=10.0)
