"""The share-file loader: finding a package's config file in the source tree or an install,
and loading a YAML mapping with the caller's exception type and a message naming the file."""

import os
import pathlib
import threading
import time

import pytest

from targeting_core import share_files
from targeting_core.share_files import MAX_FILE_BYTES, MAX_NODES, load_yaml_mapping, quote, share_file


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


def test_a_device_is_refused_without_reading_it():
    """/dev/zero would be read until the memory ran out."""
    with pytest.raises(DomainError) as raised:
        _load("/dev/zero")
    assert str(raised.value) == "cannot read thing file /dev/zero: not a regular file (a character device)"


def test_an_oversize_file_is_refused(tmp_path):
    path = tmp_path / "big.yaml"
    path.write_bytes(b"a: " + b"x" * (MAX_FILE_BYTES - 3) + b"\n")
    with pytest.raises(DomainError, match=f"cannot read thing file {path}: larger than {MAX_FILE_BYTES} bytes"):
        _load(path)



def test_a_file_of_the_size_limit_is_read(tmp_path, monkeypatch):
    monkeypatch.setattr(share_files, "MAX_FILE_BYTES", 100)
    path = tmp_path / "limit.yaml"
    path.write_bytes(b"a: " + b"x" * 97)
    assert _load(path) == {"a": "x" * 97}
    path.write_bytes(b"a: " + b"x" * 98)
    with pytest.raises(DomainError, match="larger than 100 bytes"):
        _load(path)


def test_a_value_python_cannot_hold_is_a_clear_error(tmp_path):
    path = tmp_path / "digits.yaml"
    path.write_text("a: " + "1" * 5000 + "\n")
    with pytest.raises(DomainError) as raised:
        _load(path)
    assert str(raised.value).startswith(f"thing file {path} is not valid YAML: a value cannot be read: ")
    assert len(str(raised.value)) < 400


BOMB = ("a: &a [lol,lol,lol,lol,lol,lol,lol,lol,lol]\n"
        + "".join(f"{n}: &{n} [{','.join([f'*{p}'] * 9)}]\n" for p, n in zip("abcdefg", "bcdefgh", strict=True)))
"""A 289-byte "billion laughs": 9**8 (43 million) strings once its aliases are expanded."""


def test_an_alias_bomb_is_refused_fast_with_a_short_message(tmp_path):
    assert len(BOMB) == 289
    path = tmp_path / "bomb.yaml"
    path.write_text(BOMB)
    started = time.monotonic()
    with pytest.raises(DomainError) as raised:
        _load(path)
    assert time.monotonic() - started < 2.0
    message = str(raised.value)
    assert message.startswith(f"thing file {path}: more than {MAX_NODES} values with its aliases expanded")
    assert len(message) < 300 and "\n" not in message


def test_aliases_within_the_bound_are_expanded(tmp_path):
    path = tmp_path / "aliases.yaml"
    path.write_text("base: &p [1, 2, 3]\ncopies: [*p, *p, *p]\nmerged: {<<: {k: 1}, j: 2}\n")
    assert _load(path) == {"base": [1, 2, 3], "copies": [[1, 2, 3]] * 3, "merged": {"k": 1, "j": 2}}


@pytest.mark.parametrize("content, words", [
    ("a: &r [1, *r]\n", "the alias *r names a value that contains it (recursive)"),
    ("a: " + "[" * 600 + "\n", "nested deeper than 64 levels"),  # a RecursionError without the bound
    ("a: " + "{b: " * 65 + "1" + "}" * 65 + "\n", "nested deeper than 64 levels"),
])
def test_recursive_or_deep_yaml_is_refused(tmp_path, content, words):
    path = tmp_path / "deep.yaml"
    path.write_text(content)
    with pytest.raises(DomainError) as raised:
        _load(path)
    assert str(raised.value) == f"thing file {path}: {words}"


@pytest.mark.parametrize("content", [b"a: [1, 2\n", b"a: 1\n b: 2\n", b"a: \xff\xfe\x00\n"])
def test_bad_yaml_is_named_on_one_line(tmp_path, content):
    path = tmp_path / "bad.yaml"
    path.write_bytes(content)
    with pytest.raises(DomainError, match=f"thing file {path} is not valid YAML: ") as raised:
        _load(path)
    assert "\n" not in str(raised.value) and len(str(raised.value)) < 600


def test_bad_yaml_says_where():
    with pytest.raises(DomainError) as raised:
        load_yaml_mapping(_write_tmp("a: [1, 2\n"), DomainError, "thing file")
    assert str(raised.value).endswith("while parsing a flow sequence at line 1, column 4: expected ',' or ']', "
                                      "but got '<stream end>' at line 2, column 1")


def _write_tmp(text: str) -> pathlib.Path:
    import tempfile

    handle = tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False)
    with handle:
        handle.write(text)
    return pathlib.Path(handle.name)


@pytest.mark.parametrize("value", ["x" * 10**6, [[0.5] * 1000] * 1000, {str(k): k for k in range(10**5)},
                                   "one\ntwo", 3.5])
def test_quote_is_one_short_line(value):
    text = quote(value)
    assert len(text) <= 200 and "\n" not in text
    assert quote(3.5) == "3.5" and quote("L-HIPP") == "'L-HIPP'"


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
