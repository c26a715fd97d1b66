"""Graph tests of the real /calibration node (issue 24 items 8, 20 and 4): files that would
make it expand, convert or solve without bound are refused with a one-line reason and the
calibration in force stays published; a node killed with SIGKILL comes back with the
calibration it had in force (from its state file, saying so in its log); the noise estimate
can be switched off, and the noise model survives the restart."""

import math
import signal

import pytest
import yaml

from calibration import solvers, storage, synthetic
from targeting_core import contract
from targeting_interfaces.msg import HandEyeCalibration
from targeting_interfaces.srv import ComputeCalibration, LoadCalibration

pytestmark = pytest.mark.graph

NOISE_FIELDS = ("noise_estimated", "tracker_noise_mm", "tracker_noise_deg", "base_drf_noise_mm", "base_drf_noise_deg",
                "robot_noise_mm", "robot_noise_deg", "noise_scale", "translation_noise_scale",
                "tracker_rotation_noise_scale", "base_drf_rotation_noise_scale", "robot_rotation_noise_scale")


def _same_calibration(a: HandEyeCalibration, b: HandEyeCalibration) -> bool:
    def pose(p):
        return (p.position.x, p.position.y, p.position.z, p.orientation.x, p.orientation.y, p.orientation.z,
                p.orientation.w)
    fields = ("method", "sample_count", "translation_rms_mm", "rotation_rms_deg", *NOISE_FIELDS)
    values = [(getattr(a, f), getattr(b, f)) for f in fields]
    poses = [(x, y) for name in ("tcp_t_tool", "drf_t_base")
             for x, y in zip(pose(getattr(a, name)), pose(getattr(b, name)), strict=True)]
    return (all(abs(x - y) < 1e-12 for x, y in poses)          # the file keeps 17 digits of a quaternion
            and all(x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y)) for x, y in values))


def _load(client, path):
    return client.call(LoadCalibration, contract.CALIBRATION_LOAD, LoadCalibration.Request(path=str(path)),
                       timeout=30.0, server_timeout=30.0)


def _bad_files(tmp_path, sample: dict) -> dict:
    one = yaml.safe_dump(sample, default_flow_style=True, width=10**6).strip()
    aliases = ", ".join(["*s"] * 100_000)
    files = {"alias_bomb.yaml": (f"format_version: 1\nsamples: [&s {one}, {aliases}]\n", "aliases expand"),
             "many.yaml": ("format_version: 1\nsamples:\n" + f"- {one}\n" * (solvers.MAX_SAMPLES + 1),
                           f"at most {solvers.MAX_SAMPLES}"),
             "big.yaml": ("format_version: 1\nsamples:\n" + f"- {one}\n" * (storage.MAX_FILE_BYTES // len(one) + 10),
                          "larger than")}
    for name, (text, _) in files.items():
        (tmp_path / name).write_text(text)
    return {tmp_path / name: reason for name, (_, reason) in files.items()}


def test_unbounded_files_are_refused_and_the_calibration_in_force_stays(ros, launch, tmp_path):
    calib = launch("calibration", "calibration", params={"state_file": str(tmp_path / "state.yaml")}).wait_ready()
    client = ros.client
    good, _ = synthetic.saved_calibration(tmp_path / "good.yaml", 5, seed=5)
    calibration, samples = storage.load(good)
    in_force = storage.save(tmp_path / "in_force.yaml", calibration, [])      # a calibration, no samples
    received = client.collect(HandEyeCalibration, contract.CALIBRATION_HAND_EYE)
    try:
        assert _load(client, in_force).success
        client.wait_until(lambda: received, 20.0, "the loaded calibration")
        first = received[-1]
        for path, reason in _bad_files(tmp_path, yaml.safe_load(good.read_text())["samples"][0]).items():
            response = _load(client, path)
            assert not response.success and reason in response.message, response.message
            assert "\n" not in response.message and len(response.message) < 400, response.message
            computed = client.call(ComputeCalibration, contract.CALIBRATION_COMPUTE, ComputeCalibration.Request(),
                                   timeout=30.0)
            assert not computed.success and "need at least 3 samples" in computed.message, computed.message
            assert calib.returncode is None, calib.log()[-3000:]
        late = ros.client.latest(HandEyeCalibration, contract.CALIBRATION_HAND_EYE, timeout=20.0)
        assert _same_calibration(late, first) and received[-1] is first
    except BaseException:
        print("---- calibration log ----\n" + calib.log()[-6000:])
        raise


def test_a_killed_node_comes_back_with_its_calibration(ros, launch, tmp_path):
    state_file = tmp_path / "state" / "calibration.yaml"
    params = {"state_file": str(state_file), "estimate_noise": False}
    calib = launch("calibration", "calibration", params=params).wait_ready()
    client = ros.client
    _, result = synthetic.saved_calibration(tmp_path / "good.yaml", 8, seed=6)
    samples_only = storage.save(tmp_path / "samples.yaml", None, storage.load(tmp_path / "good.yaml")[1])
    received = client.collect(HandEyeCalibration, contract.CALIBRATION_HAND_EYE)
    try:
        assert _load(client, samples_only).success
        computed = client.call(ComputeCalibration, contract.CALIBRATION_COMPUTE,
                               ComputeCalibration.Request(method="refined"), timeout=30.0)
        assert computed.success, computed.message
        assert not computed.calibration.noise_estimated             # estimate_noise false
        assert computed.calibration.tracker_noise_mm == solvers.NoiseModel().tracker_translation_mm
        client.wait_until(lambda: received, 20.0, "the computed calibration")
        before = received[-1]
        assert state_file.is_file()
        calib.signal(signal.SIGKILL)
        calib.process.wait(10.0)
        again = launch("calibration", "calibration", params=params).wait_ready()
        assert "restored the calibration in force from " + str(state_file) in again.log()
        client.wait_until(lambda: len(received) >= 2, 20.0, "the restored calibration")
        assert _same_calibration(received[-1], before), (received[-1], before)
        assert again.stop() == 0 and not state_file.exists()           # a clean stop ends the session
    except BaseException:
        print("---- calibration log ----\n" + calib.log()[-6000:])
        raise
