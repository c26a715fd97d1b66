"""Unit tests of storage.load on bad files (no ROS): every decoding, parsing and shape error is
a StorageError with a one-line reason naming the file and what is wrong, never another
exception (the node serving /calibration/load died of a UnicodeDecodeError) and never a
silent load of a wrong value."""

import math

import pytest
import yaml

from calibration import storage, synthetic


@pytest.fixture(scope="module")
def saved_doc(tmp_path_factory):
    """A calibration file of 6 simulated samples, as the node saves it, and its YAML text."""
    path, _ = synthetic.saved_calibration(tmp_path_factory.mktemp("saved") / "cal.yaml", 6, seed=4)
    return path.read_text()


def _refused(path, *fragments):
    """storage.load(path) raises StorageError; its message is one line, names the file and
    holds every fragment."""
    with pytest.raises(storage.StorageError) as raised:
        storage.load(path)
    message = str(raised.value)
    assert "\n" not in message, message
    assert str(path) in message, message
    for fragment in fragments:
        assert fragment in message, message
    return message


def _write(tmp_path, doc, name="cal.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def test_a_saved_file_loads_and_says_how_many_samples_it_holds(tmp_path, saved_doc):
    doc = yaml.safe_load(saved_doc)
    assert doc["format_version"] == storage.FORMAT_VERSION == 2
    assert list(doc)[-1] == "samples_written" and doc["samples_written"] == 6
    path = tmp_path / "cal.yaml"
    path.write_text(saved_doc)
    calibration, samples = storage.load(path)
    assert calibration.method == "shah" and len(samples) == 6


def test_a_version_1_file_without_the_count_still_loads(tmp_path, saved_doc):
    doc = yaml.safe_load(saved_doc)
    doc["format_version"] = 1
    del doc["samples_written"]
    calibration, samples = storage.load(_write(tmp_path, doc))
    assert calibration is not None and len(samples) == 6


def test_non_utf8_bytes(tmp_path, saved_doc):
    path = tmp_path / "latin1.yaml"
    path.write_bytes(saved_doc.encode() + "# réglé\n".encode("latin-1"))
    _refused(path, "not UTF-8 text", "byte 0xe9 at offset")


def test_nesting_10000_deep(tmp_path):
    path = tmp_path / "deep.yaml"
    path.write_text("calibration: " + "[" * 10000 + "]" * 10000 + "\n")
    _refused(path, "nested too deeply")


def test_deep_block_nesting(tmp_path):
    path = tmp_path / "deep_block.yaml"
    path.write_text("samples:\n" + "".join("  " * i + "- \n" for i in range(1, 1500)))
    _refused(path, "nested too deeply")


@pytest.mark.parametrize("fraction", [0.2, 0.5, 0.9, 0.999])
def test_truncated_files(tmp_path, saved_doc, fraction):
    path = tmp_path / "cut.yaml"
    path.write_text(saved_doc[:int(len(saved_doc) * fraction)])
    _refused(path)


def test_truncated_at_a_sample_boundary(tmp_path, saved_doc):
    """Cut right before a sample: valid YAML with fewer samples, caught by the count written last."""
    cut = saved_doc.rfind("\n- drf_T_tool:")
    path = tmp_path / "cut.yaml"
    path.write_text(saved_doc[:cut + 1])
    _refused(path, "truncated", "5 samples", "samples_written")


def test_invalid_yaml_is_one_line(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("calibration:\n  method: [1, 2\n  tcp_T_tool: {\n")
    _refused(path, "not valid YAML")


def test_not_a_regular_file(tmp_path):
    _refused(tmp_path, "not a regular file")
    with pytest.raises(storage.StorageError, match="not a regular file"):
        storage.load("/dev/zero")


def test_too_large(tmp_path, monkeypatch):
    monkeypatch.setattr(storage, "MAX_FILE_BYTES", 100)
    path = tmp_path / "big.yaml"
    path.write_text("samples: []\n" + "#" * 200 + "\n")
    _refused(path, "larger than", "100 bytes")


@pytest.mark.parametrize("version, fragment", [(3, "format_version 3"), ("one", "format_version"),
                                               (True, "format_version")])
def test_unknown_format_version(tmp_path, saved_doc, version, fragment):
    doc = yaml.safe_load(saved_doc)
    doc["format_version"] = version
    _refused(_write(tmp_path, doc), fragment)


CALIBRATION_FIELDS = [
    ("method", [1, 2], "calibration.method must be a string"),
    ("method", 3.5, "calibration.method must be a string"),
    ("tcp_T_tool", "identity", "calibration.tcp_T_tool must be a pose"),
    ("drf_T_base", [1, 2, 3], "calibration.drf_T_base must be a pose"),
    ("sample_count", 3.5, "calibration.sample_count must be a whole number"),
    ("sample_count", "six", "calibration.sample_count must be a whole number"),
    ("sample_count", -1, "calibration.sample_count must be >= 0"),
    ("rejected_samples", 4, "calibration.rejected_samples must be a list"),
    ("rejected_samples", ["x"], "calibration.rejected_samples[0] must be a whole number"),
    ("translation_rms_mm", "big", "calibration.translation_rms_mm must be a number"),
    ("rotation_rms_deg", [0.1], "calibration.rotation_rms_deg must be a number"),
    ("rotation_rms_deg", -0.1, "calibration.rotation_rms_deg must be >= 0"),
    ("translation_residuals_mm", {"a": 1}, "calibration.translation_residuals_mm must be a list"),
    ("rotation_residuals_deg", [0.1, "x", 0.2, 0.3, 0.4, 0.5], "calibration.rotation_residuals_deg[1] must be"),
    ("rotation_residuals_deg", [0.1], "6 translation and 1 rotation residuals"),
    ("tcp_T_tool_translation_std_mm", True, "calibration.tcp_T_tool_translation_std_mm must be a number"),
    ("tcp_T_tool_rotation_std_deg", "0.1", "calibration.tcp_T_tool_rotation_std_deg must be a number"),
    ("drf_T_base_translation_std_mm", [], "calibration.drf_T_base_translation_std_mm must be a number"),
    ("drf_T_base_rotation_std_deg", {}, "calibration.drf_T_base_rotation_std_deg must be a number"),
    ("condition_score", "good", "calibration.condition_score must be a number"),
    ("computed_at", "2020-01-01", "calibration.computed_at must be a number"),
    ("computed_at", math.inf, "calibration.computed_at must be finite"),
    ("computed_at", 1e300, "calibration.computed_at must be a UNIX time"),
    ("computed_at", -5.0, "calibration.computed_at must be a UNIX time"),
    ("sample_count", 2**32, "calibration.sample_count must be at most 4294967295"),
    ("sample_count", 10**400, "calibration.sample_count must be at most 4294967295, got a number of 401 digits"),
]


@pytest.mark.parametrize("field, value, fragment", CALIBRATION_FIELDS)
def test_wrong_types_in_the_calibration(tmp_path, saved_doc, field, value, fragment):
    doc = yaml.safe_load(saved_doc)
    doc["calibration"][field] = value
    _refused(_write(tmp_path, doc), fragment)


@pytest.mark.parametrize("field", ["tcp_T_tool", "drf_T_base"])
@pytest.mark.parametrize("null", [False, True])
def test_missing_calibration_poses(tmp_path, saved_doc, field, null):
    doc = yaml.safe_load(saved_doc)
    if null:
        doc["calibration"][field] = None
    else:
        del doc["calibration"][field]
    _refused(_write(tmp_path, doc), f"calibration.{field} is missing")


SAMPLE_FIELDS = [
    ("drf_T_tool", None, "samples[2].drf_T_tool is missing"),
    ("base_T_tcp", 7, "samples[2].base_T_tcp must be a pose"),
    ("loc_T_drf", "here", "samples[2].loc_T_drf must be a pose"),
    ("loc_T_tool", [0, 0, 0], "samples[2].loc_T_tool must be a pose"),
    ("stamp", "noon", "samples[2].stamp must be a number"),
    ("frames", 2.5, "samples[2].frames must be a whole number"),
    ("frames", -3, "samples[2].frames must be >= 0"),
    ("drf_spread_mm", "x", "samples[2].drf_spread_mm must be a number"),
    ("tool_spread_mm", -1.0, "samples[2].tool_spread_mm must be >= 0"),
    ("tool_rotation_spread_deg", [1], "samples[2].tool_rotation_spread_deg must be a number"),
]


@pytest.mark.parametrize("field, value, fragment", SAMPLE_FIELDS)
def test_wrong_types_in_a_sample(tmp_path, saved_doc, field, value, fragment):
    doc = yaml.safe_load(saved_doc)
    if value is None:
        del doc["samples"][2][field]
    else:
        doc["samples"][2][field] = value
    _refused(_write(tmp_path, doc), fragment)


@pytest.mark.parametrize("samples, fragment", [(5, "samples must be a list"), (["x"], "samples[0] must be a mapping")])
def test_wrong_samples_section(tmp_path, saved_doc, samples, fragment):
    doc = yaml.safe_load(saved_doc)
    doc["samples"] = samples
    doc.pop("samples_written")
    _refused(_write(tmp_path, doc), fragment)


@pytest.mark.parametrize("where", ["calibration.tcp_T_tool", "samples[1].drf_T_tool"])
def test_nan_in_a_pose(tmp_path, saved_doc, where):
    doc = yaml.safe_load(saved_doc)
    pose = doc["calibration"]["tcp_T_tool"] if where.startswith("calibration") else doc["samples"][1]["drf_T_tool"]
    pose["position"][1] = math.nan
    _refused(_write(tmp_path, doc), f"{where}", "not finite")


@pytest.mark.parametrize("where", ["calibration.drf_T_base", "samples[4].base_T_tcp"])
def test_non_unit_quaternion(tmp_path, saved_doc, where):
    doc = yaml.safe_load(saved_doc)
    pose = doc["calibration"]["drf_T_base"] if where.startswith("calibration") else doc["samples"][4]["base_T_tcp"]
    pose["orientation"] = [0.0, 0.0, 0.0, 0.5]
    _refused(_write(tmp_path, doc), f"{where}", "unit quaternion")


@pytest.mark.parametrize("position, fragment", [
    ([0.1, 0.2], "position must be 3 numbers"), (["0.1", 0.2, 0.3], "position[0] must be a number"),
    ([True, 0.2, 0.3], "position[0] must be a number"), ("0 0 0", "position must be 3 numbers"),
    ([0.1, 1e300, 0.3], "position [0.1, 1e+300, 0.3] m is beyond 100 m"),
    ([10**400, 0.2, 0.3], "position[0] is out of range"),
])
def test_wrong_pose_components(tmp_path, saved_doc, position, fragment):
    doc = yaml.safe_load(saved_doc)
    doc["calibration"]["tcp_T_tool"]["position"] = position
    _refused(_write(tmp_path, doc), f"calibration.tcp_T_tool.{fragment}")


def test_an_alias_bomb_is_refused_without_expanding_it(tmp_path):
    """Nested aliases make a small file a 10^9-element tree: the loader counts the expanded
    nodes from the parser's events before composing anything (and describes values without
    printing them)."""
    lines = ["a0: &a0 [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]"]
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]" for i in range(1, 9)]
    lines += ["calibration:", "  method: shah", "  tcp_T_tool: {position: *a8, orientation: [0, 0, 0, 1]}",
              "  drf_T_base: {position: [0, 0, 0], orientation: [0, 0, 0, 1]}"]
    path = tmp_path / "bomb.yaml"
    path.write_text("\n".join(lines) + "\n")
    message = _refused(path, "aliases expand it past", f"{storage.MAX_NODES} YAML nodes")
    assert len(message) < 400


def test_nesting_with_the_pure_python_parser(tmp_path, monkeypatch):
    """Without libyaml the composer recurses in Python: the depth is checked before composing."""
    monkeypatch.setattr(storage, "_LOADER", yaml.SafeLoader)
    for name, text in (("flow.yaml", "calibration: " + "[" * 10000 + "]" * 10000 + "\n"),
                       ("block.yaml", "samples:\n" + "".join("  " * i + "- \n" for i in range(1, 1500)))):
        path = tmp_path / name
        path.write_text(text)
        _refused(path, "nested too deeply (over 32 levels)")
