"""Where the /calibration node keeps the calibration in force, so that a node that was killed
comes back with it (no ROS).

The node writes the calibration in force (and its samples) to the state file whenever it
changes, loads it at start when it is there, and removes it when it stops cleanly: a
calibration holds for the setup it was made in, so a new session starts without one (as
before) while a node killed mid-session (kill -9, a crash, a respawn) restores it.
"""

from __future__ import annotations

import os
import pathlib

__all__ = ["default_path", "state_path"]

APP_DIR = "keyhole-targeting"


def default_path(environ=os.environ) -> pathlib.Path:
    """``$XDG_STATE_HOME/keyhole-targeting/calibration_domain<ROS_DOMAIN_ID>.yaml`` (else
    ``~/.local/state/...``; an XDG_STATE_HOME that is not absolute is ignored, as the XDG spec
    says): one file per ROS domain, so that graphs on other domains keep theirs."""
    state_home = environ.get("XDG_STATE_HOME", "")
    base = pathlib.Path(state_home) if os.path.isabs(state_home) else pathlib.Path.home() / ".local" / "state"
    domain = environ.get("ROS_DOMAIN_ID", "").strip()
    domain = domain if domain.isdigit() else "0"
    return base / APP_DIR / f"calibration_domain{domain}.yaml"


def state_path(parameter: str, environ=os.environ) -> pathlib.Path:
    """The state file of the node's ``state_file`` parameter ('' : :func:`default_path`)."""
    return pathlib.Path(parameter).expanduser() if parameter.strip() else default_path(environ)
