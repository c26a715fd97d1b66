"""Graph test: the real /calibration node (with /lwr_sim and /tracker_sim) answers bad
/calibration/load files and a too-short /calibration/add_sample timeout with success=false and
a reason, and goes on serving: a bad file once killed the node (UnicodeDecodeError), and a
1e-9 s timeout blamed a tracker that was running."""

import math

import pytest
import yaml

from calibration import storage, synthetic
from targeting_core import contract
from targeting_interfaces.msg import HandEyeCalibration, TrackerStatus
from targeting_interfaces.srv import AddSample, LoadCalibration, SaveCalibration

pytestmark = pytest.mark.graph


def test_bad_files_and_a_too_short_timeout_are_refused_and_the_node_serves_on(ros, launch, tmp_path):
    robot = launch("lwr_sim", "lwr_sim", params={"time_scale": 0.05})
    tracker = launch("tracker_sim", "tracker_sim", params={"seed": 3})
    calib = launch("calibration", "calibration", params={"frames_per_sample": 10})
    client = ros.client
    good, _ = synthetic.saved_calibration(tmp_path / "good.yaml", 5, seed=5)
    text = good.read_text()
    doc = yaml.safe_load(text)
    doc["calibration"]["method"] = [1, 2]
    bad_files = {
        "latin1.yaml": (text + "# réglé\n").encode("latin-1"),
        "deep.yaml": ("calibration: " + "[" * 10000 + "]" * 10000 + "\n").encode(),
        "truncated.yaml": text[:text.rfind("\n- drf_T_tool:") + 1].encode(),
        "method.yaml": yaml.safe_dump(doc, sort_keys=False).encode(),
    }
    reasons = {"latin1.yaml": "not UTF-8 text", "deep.yaml": "nested too deeply", "truncated.yaml": "truncated",
               "method.yaml": "calibration.method must be a string"}
    try:
        for name, data in bad_files.items():
            (tmp_path / name).write_bytes(data)
            response = client.call(LoadCalibration, contract.CALIBRATION_LOAD,
                                   LoadCalibration.Request(path=str(tmp_path / name)), timeout=20.0,
                                   server_timeout=30.0)
            assert not response.success, name
            assert reasons[name] in response.message and str(tmp_path / name) in response.message, response.message
            assert calib.returncode is None, calib.log()[-3000:]

        received = client.collect(HandEyeCalibration, contract.CALIBRATION_HAND_EYE)
        loaded = client.call(LoadCalibration, contract.CALIBRATION_LOAD, LoadCalibration.Request(path=str(good)))
        assert loaded.success and loaded.calibration.method == "shah", loaded.message
        client.wait_until(lambda: received and received[-1].method == "shah", 10.0, "the loaded calibration")
        saved = client.call(SaveCalibration, contract.CALIBRATION_SAVE,
                            SaveCalibration.Request(path=str(tmp_path / "again.yaml")))
        assert saved.success and len(storage.load(tmp_path / "again.yaml")[1]) == 5

        status = client.latest(TrackerStatus, contract.TRACKER_STATUS, timeout=30.0)
        tiny = client.call(AddSample, contract.CALIBRATION_ADD_SAMPLE, AddSample.Request(frames=10, timeout=1e-9))
        assert not tiny.success
        need_s = 10 / status.frame_rate_hz
        assert "too short" in tiny.message and f"{need_s:.3g} s" in tiny.message, tiny.message
        assert "tracker running" not in tiny.message
        assert tiny.sample_count == 5  # the loaded samples are untouched
        nan = client.call(AddSample, contract.CALIBRATION_ADD_SAMPLE, AddSample.Request(timeout=math.nan))
        assert not nan.success and "finite" in nan.message
    except BaseException:
        print("---- calibration log ----\n" + calib.log()[-6000:])
        raise
    for process in (robot, tracker, calib):
        assert process.returncode is None, process.log()[-2000:]
