"""Unit tests of the bounds of storage.load (no ROS): a legal-looking file must not make the
/calibration node expand, convert or solve more than it can answer promptly (issue 24 item 8:
100,000 aliases of one sample made /calibration/compute ask numpy for 37 GiB and the node
died; a 60 MB file took minutes to parse)."""

import time

import pytest
import yaml

from calibration import solvers, storage, synthetic


@pytest.fixture(scope="module")
def saved_doc(tmp_path_factory):
    """A calibration file of 6 simulated samples as the node saves it (parsed)."""
    path, _ = synthetic.saved_calibration(tmp_path_factory.mktemp("saved") / "cal.yaml", 6, seed=4)
    return yaml.safe_load(path.read_text())


def _refused_fast(path, *fragments, seconds=5.0):
    """storage.load(path) raises a one-line StorageError holding every fragment, within ``seconds``."""
    started = time.monotonic()
    with pytest.raises(storage.StorageError) as raised:
        storage.load(path)
    elapsed = time.monotonic() - started
    message = str(raised.value)
    assert "\n" not in message and len(message) < 400, message
    assert str(path) in message, message
    for fragment in fragments:
        assert fragment in message, message
    assert elapsed < seconds, f"refused after {elapsed:.1f} s"
    return message


def _sample_flow(doc) -> str:
    """One sample of ``doc`` as a one-line YAML flow mapping."""
    return yaml.safe_dump(doc["samples"][0], default_flow_style=True, width=10**6).strip()


def test_samples_that_are_100000_aliases_of_one_are_refused(tmp_path, saved_doc):
    """The battery's 401 KB file: ``samples: [&s {...}, *s, *s, ...]``."""
    aliases = ", ".join(["*s"] * 100_000)
    path = tmp_path / "alias_bomb.yaml"
    path.write_text(f"format_version: 1\nsamples: [&s {_sample_flow(saved_doc)}, {aliases}]\n")
    assert path.stat().st_size < storage.MAX_FILE_BYTES
    _refused_fast(path, "aliases", "expand")


def test_nested_aliases_under_the_sample_count_are_refused(tmp_path, saved_doc):
    """Few samples, but each an alias of a huge anchored list elsewhere in the file."""
    lines = ["format_version: 1", "a0: &a0 [" + ", ".join(["0.5"] * 100) + "]"]
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 50)}]" for i in range(1, 4)]
    lines += ["samples:", "- *a3"]
    path = tmp_path / "nested.yaml"
    path.write_text("\n".join(lines) + "\n")
    _refused_fast(path, "expand")


def test_an_oversized_file_is_refused_unread(tmp_path, saved_doc):
    """A file of valid samples past MAX_FILE_BYTES (the 60 MB file took minutes and 6 GB)."""
    one = _sample_flow(saved_doc)
    count = storage.MAX_FILE_BYTES // len(one) + 10
    path = tmp_path / "big.yaml"
    path.write_text("format_version: 1\nsamples:\n" + "".join(f"- {one}\n" for _ in range(count)))
    assert path.stat().st_size > storage.MAX_FILE_BYTES
    _refused_fast(path, "larger than", f"{storage.MAX_FILE_BYTES} bytes", seconds=2.0)


def test_more_samples_than_the_solver_takes_are_refused(tmp_path, saved_doc):
    one = _sample_flow(saved_doc)
    count = solvers.MAX_SAMPLES + 1
    path = tmp_path / "many.yaml"
    path.write_text("format_version: 1\nsamples:\n" + "".join(f"- {one}\n" for _ in range(count)))
    assert path.stat().st_size < storage.MAX_FILE_BYTES
    _refused_fast(path, f"{count} samples", f"at most {solvers.MAX_SAMPLES}")


def test_the_largest_file_allowed_loads_promptly(tmp_path, saved_doc):
    """MAX_SAMPLES samples, as save writes them, stay within every bound and load in seconds."""
    one = _sample_flow(saved_doc)
    path = tmp_path / "largest.yaml"
    path.write_text("format_version: 1\nsamples:\n" + "".join(f"- {one}\n" for _ in range(solvers.MAX_SAMPLES)))
    started = time.monotonic()
    calibration, loaded = storage.load(path)
    assert calibration is None and len(loaded) == solvers.MAX_SAMPLES
    assert time.monotonic() - started < 5.0


def test_the_solver_refuses_more_than_max_samples():
    data = synthetic.make_dataset(1, n_poses=solvers.MAX_SAMPLES + 1)
    with pytest.raises(solvers.CalibrationError, match=f"at most {solvers.MAX_SAMPLES} samples"):
        solvers.calibrate(data.drf_T_tool, data.base_T_tcp, method="shah")
