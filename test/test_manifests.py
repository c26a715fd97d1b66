"""Every package.xml declares what its package uses, and nothing more (docs/design.md §"Layers").

For an ament_python package the imports of its modules (read with ``ast``, see
project_imports.py) are its ``<exec_depend>`` (or ``<depend>``) set, and what its tests import
beyond that is its ``<test_depend>`` set:

* a project package, rclpy, ament_index_python or a message package (geometry_msgs, ...)
  is declared by its own name: ROS packages are their Python packages;
* a Python library by its rosdep key (:data:`ROSDEP_KEYS`): ``pinocchio`` is the ROS package
  of that name (PyPI: ``pin``), rosbags is ``python3-rosbags-pip`` (rosdistro's pip key; it has
  no system package). mcap is not declared: nothing imports it (rosbags writes MCAP itself);
* the standard library is not declared.

A dependency that no import shows is in :data:`RUNTIME_ONLY`, derived from the contract.
targeting_interfaces (ament_cmake) ``<depend>``s on what its interface files and its
CMakeLists use, plus action_msgs and service_msgs, which rosidl needs for actions and
services.
"""

from __future__ import annotations

import pathlib
import re
import sys
import xml.etree.ElementTree as ET

import pytest
from ament_index_python.packages import get_packages_with_prefixes

from targeting_core import contract

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import project_imports as pi

ROSDEP_KEYS = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "ruamel": "python3-ruamel.yaml",
    "matplotlib": "python3-matplotlib",
    "tqdm": "python3-tqdm",
    "pinocchio": "pinocchio",
    "rosbags": "python3-rosbags-pip",
    "pytest": "python3-pytest",
    "hypothesis": "python3-hypothesis",
    "jsonschema": "python3-jsonschema",
    "pyigtl": "python3-pyigtl-pip",
}
"""rosdep key of every third-party Python import of the packages."""

RUNTIME_ONLY = {
    "targeting_bringup": (frozenset(contract.NODE_PACKAGES.values()),
                          "its launcher starts every node's executable"),
    "targeting_bag": (frozenset(spec.msgtype.split("/")[0] for spec in contract.TOPICS),
                      "the recorder imports each recorded topic's message class by its type name"),
}
"""Run-time dependencies no import shows: ``{package: (dependencies, why)}``."""

PACKAGES = pi.ros_packages()
PYTHON_PACKAGES = sorted(p for p in PACKAGES if (PACKAGES[p] / "setup.py").is_file())
INTERFACES = "targeting_interfaces"


def manifest(package: str) -> dict[str, list[str]]:
    """``{tag: [names]}`` of a package.xml's dependency tags, in file order."""
    root = ET.parse(PACKAGES[package] / "package.xml").getroot()
    tags = {}
    for element in root:
        if element.tag.endswith("depend") or element.tag == "member_of_group":
            tags.setdefault(element.tag, []).append(element.text.strip())
    return tags


TEST_SUPPORT = {"graph_harness"}
"""The repository's own test-support modules (test/): no package to depend on."""


def rosdep_key(top: str, ros_names: set[str]) -> str | None:
    """The key a package declares for an imported top-level module (None: standard library or
    the repository's test support)."""
    if top in sys.stdlib_module_names or top in TEST_SUPPORT:
        return None
    if top in ros_names:
        return top
    if top in ROSDEP_KEYS:
        return ROSDEP_KEYS[top]
    raise KeyError(top)


@pytest.fixture(scope="module")
def ros_names() -> set[str]:
    """Every ROS package of the environment (ament index) and of the project."""
    return set(get_packages_with_prefixes()) | set(PACKAGES)


def required(package: str, files, ros_names) -> tuple[dict[str, str], list[str]]:
    """``({key: where first imported}, [unknown imports])`` of ``files``, minus the package itself."""
    keys, unknown = {}, []
    for path in files:
        for imp in pi.imports(path):
            if imp.top == package or (pathlib.Path(path).parent / f"{imp.top}.py").is_file():
                continue  # the package itself, or a support module beside the test (a test dir is no package)
            try:
                key = rosdep_key(imp.top, ros_names)
            except KeyError:
                unknown.append(f"{imp.where}: {imp.module}")
                continue
            if key is not None:
                keys.setdefault(key, f"imported at {imp.where}")
    return keys, unknown


def _compare(declared: list[str], needed: dict[str, str], what: str) -> list[str]:
    problems = [f"{name} is declared twice" for name in sorted(set(declared)) if declared.count(name) > 1]
    problems += [f"missing {what} {key} ({where})" for key, where in sorted(needed.items())
                 if key not in declared]
    problems += [f"{what} {name} is declared but not used" for name in sorted(set(declared) - set(needed))]
    return problems


def _fail_on(problems: list[str], what: str) -> None:
    if problems:
        pytest.fail(f"{what}:\n  " + "\n  ".join(problems), pytrace=False)


def runtime_needs(package: str, ros_names) -> tuple[dict[str, str], list[str]]:
    """What a package's modules need at run time: their imports and its RUNTIME_ONLY entry."""
    needed, unknown = required(package, pi.package_modules(package), ros_names)
    extra, why = RUNTIME_ONLY.get(package, (frozenset(), ""))
    needed.update({key: why for key in sorted(extra) if key not in needed and key != package})
    return needed, unknown


def _unknown(unknown: list[str]) -> list[str]:
    return [f"{u} has no rosdep key: add it to ROSDEP_KEYS" for u in unknown]


@pytest.mark.parametrize("package", PYTHON_PACKAGES)
def test_exec_depends_are_what_the_modules_import(package, ros_names):
    needed, unknown = runtime_needs(package, ros_names)
    tags = manifest(package)
    _fail_on(_unknown(unknown) + _compare(tags.get("exec_depend", []) + tags.get("depend", []), needed, "exec_depend"),
             f"{package}/package.xml")


@pytest.mark.parametrize("package", PYTHON_PACKAGES)
def test_test_depends_are_what_the_tests_import_beyond_that(package, ros_names):
    runtime, _ = runtime_needs(package, ros_names)
    needed, unknown = required(package, pi.package_tests(package), ros_names)
    needed = {key: where for key, where in needed.items() if key not in runtime}
    _fail_on(_unknown(unknown) + _compare(manifest(package).get("test_depend", []), needed, "test_depend"),
             f"{package}/package.xml")


@pytest.mark.parametrize("package", PYTHON_PACKAGES)
def test_python_packages_build_with_ament_python(package):
    root = ET.parse(PACKAGES[package] / "package.xml").getroot()
    assert root.findtext("export/build_type") == "ament_python"
    assert not manifest(package).get("buildtool_depend"), "ament_python packages need no buildtool_depend"


def _interface_references() -> dict[str, str]:
    """``{package: file}`` of every package named by a field type of an interface file."""
    refs = {}
    for path in sorted((PACKAGES[INTERFACES]).glob("*/*.*")):
        if path.suffix in (".msg", ".srv", ".action"):
            for line in path.read_text().splitlines():
                match = re.match(r"\s*([a-z][a-z0-9_]*)/[A-Z]\w*", line.split("#")[0])
                if match:
                    refs.setdefault(match.group(1), path.name)
    return refs


def test_interface_package_depends_on_what_its_interfaces_use():
    directory = PACKAGES[INTERFACES]
    cmake = (directory / "CMakeLists.txt").read_text()
    found = set(re.findall(r"find_package\((\w+)", cmake)) - {"ament_cmake", "rosidl_default_generators"}
    listed = set(re.search(r"DEPENDENCIES([\s\w]*)\)", cmake).group(1).split())
    refs = _interface_references()
    assert set(refs) <= listed, f"interface files use {sorted(set(refs) - listed)}: add them to DEPENDENCIES"
    needed = {name: "CMakeLists.txt" for name in found | listed} | refs
    if any((directory / "srv").glob("*.srv")) or any((directory / "action").glob("*.action")):
        needed.setdefault("service_msgs", "rosidl, for services and actions")
    if any((directory / "action").glob("*.action")):
        needed.setdefault("action_msgs", "rosidl, for actions")
    tags = manifest(INTERFACES)
    _fail_on(_compare(tags.get("depend", []), needed, "depend"), f"{INTERFACES}/package.xml")
    assert sorted(tags["buildtool_depend"]) == ["ament_cmake", "rosidl_default_generators"]
    assert tags["exec_depend"] == ["rosidl_default_runtime"]
    assert tags["member_of_group"] == ["rosidl_interface_packages"]


def test_project_dependencies_have_no_cycle():
    """colcon orders packages by every dependency kind, tests included: a cycle stops the build."""
    edges = {package: {name for names in manifest(package).values() for name in names if name in PACKAGES}
             for package in PACKAGES}
    done, active = set(), []

    def visit(package):
        if package in active:
            pytest.fail("dependency cycle: " + " -> ".join([*active[active.index(package):], package]))
        if package not in done:
            active.append(package)
            for dep in sorted(edges[package]):
                visit(dep)
            active.pop()
            done.add(package)

    for package in sorted(PACKAGES):
        visit(package)
    assert "targeting_core" in edges["targeting_bringup"]


# ------------------------------------------------------------------ the checker itself

def test_keys_of_imports(ros_names):
    assert rosdep_key("numpy", ros_names) == "python3-numpy"
    assert rosdep_key("pinocchio", ros_names) == "pinocchio"
    assert rosdep_key("geometry_msgs", ros_names) == "geometry_msgs"
    assert rosdep_key("rclpy", ros_names) == "rclpy"
    assert rosdep_key("tracker_sim", ros_names) == "tracker_sim"
    assert rosdep_key("pathlib", ros_names) is None
    with pytest.raises(KeyError):
        rosdep_key("cv2", ros_names)


def test_compare_names_missing_unused_and_duplicate():
    problems = _compare(["rclpy", "python3-yaml", "rclpy"], {"rclpy": "a.py:1", "python3-numpy": "b.py:2"}, "dep")
    assert problems == ["rclpy is declared twice", "missing dep python3-numpy (b.py:2)",
                        "dep python3-yaml is declared but not used"]
    assert _compare(["rclpy"], {"rclpy": "a.py:1"}, "dep") == []
