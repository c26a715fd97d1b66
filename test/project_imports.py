"""What the project's Python files import, read from their source with ``ast`` (nothing is
imported): the input of test/test_layers.py and test/test_manifests.py.

Every ``import`` and ``from ... import`` counts, wherever it stands (module level, inside a
function, under ``if TYPE_CHECKING``), and so does ``importlib.import_module("name")`` with
a literal name. An import is *guarded* when it sits in the body of a ``try`` whose handler
catches ImportError, ModuleNotFoundError, Exception or BaseException (or everything).
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import pathlib
import xml.etree.ElementTree as ET

ROOT = pathlib.Path(__file__).resolve().parents[1]
SRC = ROOT / "ros_ws" / "src"

GUARD_EXCEPTIONS = frozenset({"ImportError", "ModuleNotFoundError", "Exception", "BaseException"})
INTERFACE_KINDS = frozenset({"msg", "srv", "action"})


@dataclasses.dataclass(frozen=True)
class Import:
    """One imported module: ``from a.b import c, d`` is ``module="a.b", names=("c", "d")``."""

    module: str
    names: tuple[str, ...]
    path: pathlib.Path
    line: int
    guarded: bool

    @property
    def top(self) -> str:
        return self.module.split(".")[0]

    @property
    def where(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line}"

    @property
    def is_rclpy(self) -> bool:
        return self.top == "rclpy"

    @property
    def is_interface(self) -> bool:
        """A rosidl-generated message, service or action module (``geometry_msgs.msg``)."""
        parts = self.module.split(".")
        return len(parts) > 1 and parts[1] in INTERFACE_KINDS


def ros_packages() -> dict[str, pathlib.Path]:
    """``{name: directory}`` of every package (a ``package.xml``) under ros_ws/src."""
    return {ET.parse(xml).getroot().findtext("name"): xml.parent for xml in sorted(SRC.glob("*/package.xml"))}


def _python_files(directory: pathlib.Path) -> list[pathlib.Path]:
    return sorted(p for p in directory.rglob("*.py") if "__pycache__" not in p.parts)


def package_modules(package: str) -> list[pathlib.Path]:
    """The Python modules a package installs (``ros_ws/src/<pkg>/<pkg>/``), not its tests."""
    return _python_files(SRC / package / package)


def package_tests(package: str) -> list[pathlib.Path]:
    return _python_files(SRC / package / "test")


def project_python_files() -> list[pathlib.Path]:
    """Every Python file of the project: packages, their tests, test/, bench/, scripts."""
    files = _python_files(SRC) + _python_files(ROOT / "test") + _python_files(ROOT / "bench")
    files += [ROOT / "conftest.py"]
    return files + [p for p in sorted((ROOT / "scripts").iterdir()) if p.is_file() and _is_python(p)]


def _is_python(path: pathlib.Path) -> bool:
    if path.suffix == ".py":
        return True
    first = path.read_text(errors="replace").split("\n", 1)[0]
    return first.startswith("#!") and "python" in first


def module_name(path: pathlib.Path) -> str:
    """``targeting_core.se3`` for ros_ws/src/targeting_core/targeting_core/se3.py."""
    parts = list(path.relative_to(SRC).with_suffix("").parts[1:])
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _catches_import_error(handler: ast.ExceptHandler) -> bool:
    if handler.type is None:
        return True
    types = handler.type.elts if isinstance(handler.type, ast.Tuple) else [handler.type]
    return any((isinstance(t, ast.Name) and t.id in GUARD_EXCEPTIONS)
               or (isinstance(t, ast.Attribute) and t.attr in GUARD_EXCEPTIONS) for t in types)


def _guarded_nodes(tree: ast.AST) -> set[int]:
    try_types = (ast.Try, *((ast.TryStar,) if hasattr(ast, "TryStar") else ()))
    guarded = set()
    for node in ast.walk(tree):
        if isinstance(node, try_types) and any(_catches_import_error(h) for h in node.handlers):
            guarded.update(id(inner) for statement in node.body for inner in ast.walk(statement))
    return guarded


def _package_of(path: pathlib.Path) -> list[str]:
    """The package a file belongs to, as parts, for relative imports ([] outside ros_ws/src)."""
    if not path.is_relative_to(SRC):
        return []
    parts = module_name(path).split(".")
    return parts if path.name == "__init__.py" else parts[:-1]


@functools.cache
def imports(path: pathlib.Path) -> tuple[Import, ...]:
    """Every import of one file, in source order."""
    tree = ast.parse(path.read_text(), filename=str(path))
    guarded = _guarded_nodes(tree)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [Import(alias.name, (), path, node.lineno, id(node) in guarded) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            module = node.module or ""
            if node.level:
                package = _package_of(path)
                module = ".".join([*package[:len(package) - node.level + 1], *([module] if module else [])])
            found.append(Import(module, tuple(a.name for a in node.names), path, node.lineno, id(node) in guarded))
        elif (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str) and _is_import_call(node.func)):
            found.append(Import(node.args[0].value, (), path, node.lineno, id(node) in guarded))
    return tuple(sorted(found, key=lambda imp: imp.line))


def _is_import_call(func: ast.expr) -> bool:
    return ((isinstance(func, ast.Attribute) and func.attr == "import_module")
            or (isinstance(func, ast.Name) and func.id in ("import_module", "__import__")))
