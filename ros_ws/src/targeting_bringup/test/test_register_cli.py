"""scripts/register without a graph: refusals before anything is touched, the hands, the retries,
the table, the --json record and the exit codes."""

import json
import math

import numpy as np
import pytest

from registration.solvers import RegistrationError
from targeting_bringup import register_cli
from targeting_core import markups as mk
from targeting_core import se3
from targeting_core.ros_conversions import matrix_to_pose_msg
from targeting_interfaces.msg import RegistrationResult
from targeting_interfaces.srv import TouchFiducial

IMAGE_MM = np.array([[0.0, 0.0, 0.0], [50.0, 0.0, 0.0], [0.0, 60.0, 0.0], [0.0, 0.0, 70.0]])


def fiducial_set(fle_mm=0.3, path="phantom.mrk.json"):
    return mk.FiducialSet(("F1", "F2", "F3", "F4"), IMAGE_MM, fle_mm, path)


def result_msg(outlier=""):
    patient_T_image_m = se3.make_pose(se3.axis_angle_rotation(np.array([0.0, 0.0, 1.0]), 0.4), [0.1, -0.02, 0.3])
    return RegistrationResult(
        patient_t_image=matrix_to_pose_msg(patient_T_image_m), fre_mm=0.25, fiducial_names=["F1", "F2", "F3", "F4"],
        residuals_mm=[0.1, 0.2, 0.5 if outlier else 0.3, 0.15], fle_mm=0.5, fle_from_fre_mm=0.35, outlier=outlier,
        message="F3 is an outlier: ..." if outlier else "clean: ...", pointer_t_tip_mm=[1.0, 2.0, 160.0])


def test_the_imaging_fle_comes_from_the_option_or_the_file():
    assert register_cli.image_fle_mm(fiducial_set(0.3), None) == 0.3
    assert register_cli.image_fle_mm(fiducial_set(0.3), 0.5) == 0.5
    assert register_cli.image_fle_mm(fiducial_set(None), 0.2) == 0.2
    with pytest.raises(RegistrationError, match="phantom.mrk.json: states no imaging FLE .* give --image-fle-mm"):
        register_cli.image_fle_mm(fiducial_set(None), None)
    with pytest.raises(RegistrationError, match="the imaging FLE must be finite and >= 0 mm, got -0.1"):
        register_cli.image_fle_mm(fiducial_set(None), -0.1)


@pytest.mark.parametrize(("argv", "words"), [
    (["--pivot-duration-s", "nan"], "--pivot-duration-s must be finite and >= 0, got nan"),
    (["--touch-duration-s", "-1"], "--touch-duration-s must be finite and >= 0, got -1.0"),
    (["--attempts", "0"], "--attempts must be >= 1, got 0"),
])
def test_bad_options_are_refused(argv, words):
    with pytest.raises(RegistrationError, match=words):
        register_cli.check_options(register_cli.build_parser().parse_args(["f.mrk.json", *argv]))


def test_main_refuses_a_missing_file_and_a_file_without_fle_before_any_graph(tmp_path, capsys):
    assert register_cli.main([str(tmp_path / "missing.mrk.json")]) == register_cli.EXIT_FAILED
    assert "register refused: " in capsys.readouterr().err
    path = mk.write_fiducials(tmp_path / "no_fle.mrk.json", fiducial_set(None))
    assert register_cli.main([str(path)]) == register_cli.EXIT_FAILED
    assert "states no imaging FLE" in capsys.readouterr().err


def test_a_person_is_prompted_and_an_empty_terminal_stops_the_procedure():
    asked = []
    hand = register_cli.PersonHand(ask=asked.append)
    hand.touch("F3")
    assert asked == ["touch F3, then press Enter "]

    def closed(_text):
        raise EOFError

    with pytest.raises(RegistrationError, match="no answer on the terminal to: touch F2"):
        register_cli.PersonHand(ask=closed).touch("F2")


class FakeClient:
    """Answers touches from a script of (success, message) per call, records parameter changes."""

    def __init__(self, answers):
        self.answers, self.requests, self.parameters = list(answers), [], []

    def call(self, srv_type, name, request, timeout):
        assert srv_type is TouchFiducial and timeout > request.duration_s
        self.requests.append(request.name)
        success, message = self.answers.pop(0)
        return TouchFiducial.Response(success=success, message=message)

    def set_parameters(self, node, values):
        self.parameters.append((node, values))


def test_touches_are_retried_then_given_up_with_the_nodes_reason(capsys):
    client = FakeClient([(False, "touch refused: not still"), (True, "F1 touched"), (True, "F2 touched")])
    touched = register_cli.touch_all(client, register_cli.SimulatedHand(client), ("F1", "F2"), 1.0, 3)
    assert [r.message for r in touched] == ["F1 touched", "F2 touched"]
    assert client.requests == ["F1", "F1", "F2"]
    assert client.parameters[0] == ("tracker_sim", {"hand_mode": "touch", "hand_fiducial": "F1"})
    assert "touch 1/2: touch refused: not still (try 1 of 3)" in capsys.readouterr().out
    client = FakeClient([(False, "touch refused: pointer not seen")] * 2)
    with pytest.raises(RegistrationError, match="F1 could not be touched: touch refused: pointer not seen"):
        register_cli.touch_all(client, register_cli.SimulatedHand(client), ("F1",), 0.0, 2)


def test_the_table_names_each_residual_the_fle_split_and_the_outlier():
    lines = register_cli.table(result_msg("F3"), image_fle=0.3)
    assert lines[2].startswith("F1       |      0.100")
    assert lines[4] == "F3       |      0.500   <- outlier"
    assert "FRE 0.250 mm over 4 fiducials (the FLE it implies: 0.350 mm)" in lines
    assert "FLE used 0.500 mm (imaging 0.300 mm, pointer and touch 0.400 mm)" in lines
    assert lines[-1] == "F3 is an outlier: ..."
    assert register_cli.table(result_msg(), 0.3)[-1] == "clean: ..."


def test_the_json_record_carries_the_pose_in_mm():
    record = json.loads(json.dumps(register_cli.record(result_msg(), 0.3, "f.mrk.json")))
    pose = np.array(record["patient_T_image"])
    assert np.allclose(pose[:3, 3], [100.0, -20.0, 300.0])
    assert math.isclose(se3.rotation_angle(pose), 0.4, abs_tol=1e-9)
    assert record["residuals_mm"] == {"F1": 0.1, "F2": 0.2, "F3": 0.3, "F4": 0.15}
    assert record["pointer_t_tip_mm"] == [1.0, 2.0, 160.0] and record["outlier"] is None
    assert (record["fre_mm"], record["fle_mm"], record["image_fle_mm"]) == (0.25, 0.5, 0.3)
    assert register_cli.record(result_msg("F3"), 0.3)["outlier"] == "F3"

