"""The share-file loader: finding a package's config file in the source tree or an install,
and loading a YAML mapping with the caller's exception type and a message naming the file."""

import os
import pathlib
import threading

import pytest

from targeting_core.share_files import load_yaml_mapping, share_file


class DomainError(ValueError):
    """Stands for a caller's own exception type (LineError, PlanError, SceneError)."""


def _load(path):
    return load_yaml_mapping(path, DomainError, "thing file")


def test_a_mapping_is_returned(tmp_path):
    path = tmp_path / "good.yaml"
    path.write_text("a: 1\nb: [2, 3]\n")
    assert _load(path) == {"a": 1, "b": [2, 3]}
    assert _load(str(path)) == {"a": 1, "b": [2, 3]}


def test_a_missing_file_cannot_be_read(tmp_path):
    path = tmp_path / "missing.yaml"
    with pytest.raises(DomainError, match=f"cannot read thing file {path}: .*No such file"):
        _load(path)


def test_a_directory_is_refused(tmp_path):
    with pytest.raises(DomainError, match=r"cannot read thing file .*: not a regular file \(a directory\)"):
        _load(tmp_path)


def test_a_fifo_is_refused_without_waiting_for_a_writer(tmp_path):
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    outcome = []

    def load():
        try:
            _load(fifo)
        except DomainError as exc:
            outcome.append(str(exc))

    reader = threading.Thread(target=load, daemon=True)
    reader.start()
    reader.join(timeout=5.0)
    if reader.is_alive():  # release the blocked reader before failing
        os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
        pytest.fail("loading a FIFO blocked")
    assert outcome == [f"cannot read thing file {fifo}: not a regular file (a FIFO)"]


@pytest.mark.parametrize("content", [b"a: [1, 2\n", b"a: 1\n b: 2\n", b"a: \xff\xfe\x00\n"])
def test_bad_yaml_is_named(tmp_path, content):
    path = tmp_path / "bad.yaml"
    path.write_bytes(content)
    with pytest.raises(DomainError, match=f"thing file {path} is not valid YAML: "):
        _load(path)


@pytest.mark.parametrize("content, got", [("", "an empty file"), ("# only a comment\n", "an empty file"),
                                          ("- 1\n- 2\n", "a list"), ("just text\n", "a str"), ("3\n", "a int")])
def test_anything_but_a_mapping_is_refused(tmp_path, content, got):
    path = tmp_path / "other.yaml"
    path.write_text(content)
    with pytest.raises(DomainError) as raised:
        _load(path)
    assert str(raised.value) == f"thing file {path} must be a mapping at the top level, got {got}"


def _module(root: pathlib.Path) -> pathlib.Path:
    module = root / "pkg" / "mod.py"
    module.parent.mkdir(parents=True)
    module.write_text("")
    return module


def _config(share: pathlib.Path) -> pathlib.Path:
    path = share / "config" / "thing.yaml"
    path.parent.mkdir(parents=True)
    path.write_text("a: 1\n")
    return path


def test_share_file_prefers_the_source_tree(tmp_path, monkeypatch):
    source = _config(tmp_path / "src" / "pkg")
    module = _module(tmp_path / "src" / "pkg")
    _config(tmp_path / "prefix" / "share" / "pkg")
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "prefix"))
    assert share_file("pkg", "config/thing.yaml", module, DomainError, "thing file") == source


def test_share_file_finds_the_install_holding_the_module(tmp_path, monkeypatch):
    monkeypatch.setenv("AMENT_PREFIX_PATH", "")
    installed = _config(tmp_path / "prefix" / "share" / "pkg")
    module = _module(tmp_path / "prefix" / "lib" / "python3.11" / "site-packages")
    assert share_file("pkg", pathlib.Path("config") / "thing.yaml", module, DomainError, "thing file") == installed


def test_share_file_finds_an_ament_prefix(tmp_path, monkeypatch):
    installed = _config(tmp_path / "other" / "share" / "pkg")
    monkeypatch.setenv("AMENT_PREFIX_PATH", os.pathsep.join(["", str(tmp_path / "none"), str(tmp_path / "other")]))
    module = _module(tmp_path / "src" / "pkg")
    assert share_file("pkg", "config/thing.yaml", module, DomainError, "thing file") == installed


def test_share_file_lists_where_it_looked(tmp_path, monkeypatch):
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "prefix"))
    module = _module(tmp_path / "src" / "pkg")
    (tmp_path / "src" / "pkg" / "config" / "thing.yaml").mkdir(parents=True)  # a directory is no file
    with pytest.raises(DomainError) as raised:
        share_file("pkg", "config/thing.yaml", module, DomainError, "thing file")
    relative = pathlib.Path("config") / "thing.yaml"
    # the source tree, the install the module would be in (<prefix>/lib/pythonX.Y/site-packages), the ament prefix
    looked = [tmp_path / "src" / "pkg" / relative, tmp_path.parent / "share" / "pkg" / relative,
              tmp_path / "prefix" / "share" / "pkg" / relative]
    assert str(raised.value) == "default thing file not found; looked in: " + ", ".join(map(str, looked))
