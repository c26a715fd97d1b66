"""Every command of scripts/ answers ``--help``: exit 0 and a usage line naming the script."""

import pathlib
import subprocess

import pytest

SCRIPTS = pathlib.Path(__file__).resolve().parents[1] / "scripts"
WITH_HELP = [name for name in ("bringup", "target", "calibrate", "analyse", "replay", "sweep", "plan", "register")
             if (SCRIPTS / name).exists()]


def test_the_documented_scripts_exist():
    assert {"bringup", "target", "calibrate", "analyse", "replay", "sweep"} <= set(WITH_HELP)


@pytest.mark.parametrize("name", WITH_HELP)
def test_help_exits_0_with_a_usage_line(name):
    done = subprocess.run([str(SCRIPTS / name), "--help"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.startswith(f"usage: scripts/{name} "), done.stdout[:500]
