"""The packages form layers that only point down (docs/design.md §"Layers").

    targeting_interfaces < targeting_core < {tracker_sim, lwr_sim, calibration, registration, targeting_study}
        < targeting_bag
        < targeting_bringup

Read from the source of every module a package installs (its tests are not checked: a test
may drive anything below or beside it):

* a module imports only its own package and packages of lower layers; packages of one layer
  never import each other;
* rclpy (contexts, nodes, executors, QoS) is imported only by ROS glue: modules named
  ``*_node.py`` (a node) or ``ros_*.py`` (shared glue such as ``targeting_core.ros_client``),
  and the few modules of :data:`RCLPY_ALLOWED`. Command-line tools reach the graph through
  ``targeting_core.ros_client.GraphClient``. Message, service and action types (rosidl
  packages such as ``geometry_msgs.msg``) may be imported wherever ROS-typed data is built or
  read, e.g. a CLI filling a goal for GraphClient;
* the modules of :data:`ROS_FREE` (the pure cores the design promises) reach neither rclpy
  nor any message package, not even through other project modules;
* no import anywhere in the project is guarded (``try: import X`` / ``except ImportError``):
  a dependency is declared and imported, so a broken one fails loudly instead of silently
  dropping a feature;
* no installed module imports the test support of test/ (:data:`TEST_SUPPORT`, e.g. the graph
  harness ``graph_harness``): what ships must not need the tests;
* no Python module of the project is longer than :data:`MAX_MODULE_LINES`.
"""

from __future__ import annotations

import fnmatch
import pathlib
import sys
import xml.etree.ElementTree as ET

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import project_imports as pi

LAYERS = {
    "targeting_interfaces": 0,
    "tf2_msgs": 0,
    "control_msgs": 0,
    "targeting_core": 1,
    "tracker_sim": 2,
    "lwr_sim": 2,
    "calibration": 2,
    "registration": 2,
    "targeting_study": 2,
    "robot_bridge": 2,
    "igtl_bridge": 2,
    "targeting_bag": 3,
    "targeting_bringup": 4,
}
"""Layer of every package under ros_ws/src; a package may import only lower layers."""

RCLPY_GLUE = ("*_node.py", "ros_*.py")
RCLPY_ALLOWED = {
    "targeting_bag/replay.py": "the replayer is itself a node: it publishes the bag's messages and /clock",
}
"""Modules that may import rclpy although their name does not say so, each with its reason."""

ROS_FREE = {
    "targeting_core": ("contract", "se3", "law", "loop", "adaptive", "sweep", "line", "plan", "reference", "safety",
                       "alignment", "share_files", "domains", "markups", "arm_claim"),
    "targeting_study": ("perturbations", "study", "study_figures", "sweep_cli"),
    "tracker_sim": ("optotrak", "tracker_config", "pose_fit", "scene", "camera", "hand", "igtl_out"),
    "igtl_bridge": ("stream", "link", "live_state"),
    "registration": ("solvers", "tre", "touching"),
    "lwr_sim": ("kinematics", "kinematic_errors", "trajectory", "urdf_tree", "jtc"),
    "robot_bridge": ("chain", "motion"),
    "calibration": ("solvers", "refinement", "planning", "sampling", "storage", "synthetic", "procedure"),
    "targeting_bag": ("analysis", "bagfile", "playback", "report", "synthetic", "topics", "tf_tree", "cell_view",
                      "browser", "records", "summary", "truth", "registration_view", "synthetic_plan"),
    "targeting_bringup": ("graph_protocol", "graph_report", "graph_figures", "plan_check", "plan_image",
                          "plan_records"),
}
"""Modules that must reach neither rclpy nor a message package, directly or transitively."""

PYTHON_PACKAGES = sorted(p for p in LAYERS if pi.package_modules(p))

TEST_SUPPORT = frozenset({"graph_harness", "conftest", "test",
                          *(path.stem for path in (pi.ROOT / "test").glob("*.py"))})
"""Top-level names under which test/ is imported (its modules sit on the tests' sys.path)."""

MAX_MODULE_LINES = 600
"""Longest Python module of the project, in lines: a longer one holds more than one concern."""


def _fail_on(problems: list[str], what: str) -> None:
    if problems:
        pytest.fail(f"{what}:\n  " + "\n  ".join(problems), pytrace=False)


def test_every_package_has_a_layer():
    assert set(pi.ros_packages()) == set(LAYERS), "place every package of ros_ws/src in LAYERS"
    python = {name for name, directory in pi.ros_packages().items()
              if ET.parse(directory / "package.xml").getroot().findtext("export/build_type") == "ament_python"}
    assert set(PYTHON_PACKAGES) == python, "the checks read exactly the modules of the ament_python packages"


def _imports_of(package: str) -> list[pi.Import]:
    return [imp for path in pi.package_modules(package) for imp in pi.imports(path)]


def layer_violations(package: str, imports) -> list[str]:
    """The imports of ``package`` that reach its own layer or a higher one."""
    level = LAYERS[package]
    return [f"{imp.where}: {package} (layer {level}) imports {imp.module} (layer {LAYERS[imp.top]})"
            for imp in imports if imp.top in LAYERS and imp.top != package and LAYERS[imp.top] >= level]


@pytest.mark.parametrize("package", PYTHON_PACKAGES)
def test_imports_point_down(package):
    _fail_on(layer_violations(package, _imports_of(package)), "imports up or sideways")


def _rclpy_allowed(path: pathlib.Path) -> bool:
    relative = path.relative_to(pi.SRC).parts
    return (any(fnmatch.fnmatch(path.name, pattern) for pattern in RCLPY_GLUE)
            or "/".join(relative[1:]) in RCLPY_ALLOWED)


@pytest.mark.parametrize("package", PYTHON_PACKAGES)
def test_rclpy_only_in_ros_glue(package):
    _fail_on([f"{imp.where}: {imp.module}" for path in pi.package_modules(package) if not _rclpy_allowed(path)
              for imp in pi.imports(path) if imp.is_rclpy],
             "rclpy outside *_node.py / ros_*.py (CLIs use targeting_core.ros_client)")


def test_rclpy_allowlist_is_current():
    for relative in RCLPY_ALLOWED:
        path = pi.SRC / relative.split("/")[0] / relative
        assert path.is_file(), f"RCLPY_ALLOWED names {relative}, which does not exist"
        assert any(imp.is_rclpy for imp in pi.imports(path)), f"{relative} no longer imports rclpy: drop it"
        assert not any(fnmatch.fnmatch(path.name, pattern) for pattern in RCLPY_GLUE), \
            f"{relative} is ROS glue by its name already: drop it from RCLPY_ALLOWED"


def _module_graph():
    """``{module: (project modules it imports, its direct ROS imports)}`` over every package."""
    paths = {pi.module_name(path): path for package in PYTHON_PACKAGES for path in pi.package_modules(package)}
    graph = {}
    for name, path in paths.items():
        edges, ros = set(), []
        for imp in pi.imports(path):
            if imp.is_rclpy or imp.is_interface or imp.top == "targeting_interfaces":
                ros.append(imp)
            elif imp.top in LAYERS:
                submodules = [f"{imp.module}.{n}" for n in imp.names if f"{imp.module}.{n}" in paths]
                edges.update(submodules or [imp.module])
        graph[name] = (edges & set(paths), ros)
    return graph


def _path_to_ros(graph, start):
    """The chain of imports from ``start`` to its first ROS import, or None."""
    seen, stack = {start}, [(start, [start])]
    while stack:
        name, chain = stack.pop()
        edges, ros = graph[name]
        if ros:
            return " -> ".join(chain) + f" -> {ros[0].module} ({ros[0].where})"
        for nxt in sorted(edges - seen):
            seen.add(nxt)
            stack.append((nxt, [*chain, nxt]))
    return None


def test_pure_modules_reach_no_ros():
    graph = _module_graph()
    names = [f"{package}.{module}" for package, modules in ROS_FREE.items() for module in modules]
    missing = [name for name in names if name not in graph]
    assert not missing, f"ROS_FREE names modules that do not exist: {missing}"
    _fail_on([chain for name in names if (chain := _path_to_ros(graph, name))], "ROS-free modules that reach ROS")


def imports_of_test_support(imports) -> list[str]:
    """The imports among ``imports`` that reach the test support of test/."""
    return [f"{imp.where}: {imp.module}" for imp in imports if imp.top in TEST_SUPPORT]


@pytest.mark.parametrize("package", PYTHON_PACKAGES)
def test_installed_modules_import_no_test_support(package):
    _fail_on(imports_of_test_support(_imports_of(package)), "installed modules importing test/ (move what they need "
             "into the package, or the code into test/)")


def test_no_module_is_too_long():
    lengths = {path: len(path.read_text().splitlines()) for path in pi.project_python_files()}
    _fail_on([f"{path.relative_to(pi.ROOT)}: {n} lines" for path, n in lengths.items() if n > MAX_MODULE_LINES],
             f"modules over {MAX_MODULE_LINES} lines (split them by concern)")


def test_no_guarded_imports():
    _fail_on([f"{imp.where}: {imp.module}" for path in pi.project_python_files() for imp in pi.imports(path)
              if imp.guarded], "imports inside try/except ImportError (import it unguarded; declare it)")


# ------------------------------------------------------------------ the checker itself

def _scan(tmp_path, source, name="mod.py"):
    path = tmp_path / name
    path.write_text(source)
    return pi.imports(path)


def test_scanner_sees_every_kind_of_import(tmp_path):
    found = _scan(tmp_path, (
        "import os\n"
        "from targeting_core import se3, law\n"
        "def f():\n"
        "    import rclpy.node\n"
        "    return importlib.import_module('targeting_bringup.graph')\n"
        "if TYPE_CHECKING:\n"
        "    from geometry_msgs.msg import Pose\n"))
    assert [(imp.module, imp.line) for imp in found] == [
        ("os", 1), ("targeting_core", 2), ("rclpy.node", 4), ("targeting_bringup.graph", 5), ("geometry_msgs.msg", 7)]
    assert found[1].names == ("se3", "law")
    assert [imp.is_rclpy for imp in found] == [False, False, True, False, False]
    assert [imp.is_interface for imp in found] == [False, False, False, False, True]
    assert not any(imp.guarded for imp in found)


@pytest.mark.parametrize("handler", ["except ImportError:\n    pass\n",
                                     "except (OSError, ModuleNotFoundError):\n    X = None\n",
                                     "except Exception as exc:\n    raise SystemExit(exc)\n",
                                     "except:\n    pass\n"])
def test_scanner_flags_guarded_imports(tmp_path, handler):
    found = _scan(tmp_path, "try:\n    from targeting_bringup import graph\n" + handler + "import numpy\n")
    assert [(imp.module, imp.guarded) for imp in found] == [("targeting_bringup", True), ("numpy", False)]


def test_scanner_ignores_imports_in_unrelated_handlers(tmp_path):
    found = _scan(tmp_path, "try:\n    import yaml\nexcept KeyError:\n    import json\n")
    assert [(imp.module, imp.guarded) for imp in found] == [("yaml", False), ("json", False)]


def test_scanner_resolves_relative_imports(tmp_path, monkeypatch):
    monkeypatch.setattr(pi, "SRC", tmp_path)
    (tmp_path / "pkg" / "pkg" / "sub").mkdir(parents=True)
    found = _scan(tmp_path / "pkg" / "pkg" / "sub", "from . import a\nfrom ..b import c\n")
    assert [(imp.module, imp.names) for imp in found] == [("pkg.sub", ("a",)), ("pkg.b", ("c",))]


def test_a_cycle_and_a_sideways_import_are_violations():
    def fake(module):
        return pi.Import(module, (), pi.ROOT / "x.py", 1, False)

    assert layer_violations("targeting_core", [fake("targeting_bringup.graph_sweep")])
    assert layer_violations("tracker_sim", [fake("lwr_sim.kinematics")])
    assert layer_violations("targeting_bag", [fake("targeting_bringup")])
    assert not layer_violations("targeting_bag", [fake("tracker_sim.scene"), fake("targeting_interfaces.msg"),
                                                  fake("targeting_bag.bagfile"), fake("numpy")])


def test_an_import_of_the_test_support_is_found():
    def fake(module):
        return pi.Import(module, (), pi.SRC / "a" / "a" / "m.py", 1, False)

    assert TEST_SUPPORT >= {"graph_harness", "project_imports", "test_layers"}
    assert len(imports_of_test_support([fake("graph_harness"), fake("test.graph_harness"), fake("conftest")])) == 3
    assert not imports_of_test_support([fake("targeting_core.testing_tools"), fake("pytest"), fake("harness")])


def test_pure_module_reaching_ros_through_a_helper_is_found():
    imp = pi.Import("geometry_msgs.msg", ("Pose",), pi.SRC / "a" / "a" / "glue.py", 3, False)
    graph = {"a.pure": ({"a.helper"}, []), "a.helper": ({"a.glue"}, []), "a.glue": (set(), [imp])}
    assert _path_to_ros(graph, "a.pure") == ("a.pure -> a.helper -> a.glue -> geometry_msgs.msg"
                                             " (ros_ws/src/a/a/glue.py:3)")
    assert _path_to_ros(graph, "a.pure") and _path_to_ros({"b": (set(), [])}, "b") is None
