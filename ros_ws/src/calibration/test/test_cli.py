"""Unit tests of scripts/calibrate's output and exit codes, with the action call replaced (no ROS)."""

import pathlib
import re
from types import SimpleNamespace

import pytest

from calibration import cli, synthetic


@pytest.fixture
def saved(tmp_path):
    """A calibration file of 12 simulated samples, the way the node saves it, and its result."""
    return synthetic.saved_calibration(tmp_path / "cal.yaml", 12, seed=2, method="refined")


def test_main_prints_progress_result_and_residual_table(monkeypatch, capsys, saved):
    path, calibrated = saved
    sent = {}

    def fake_run(poses, rotation_deg, translation_mm, method, seed, save_path, timeout, server_timeout, on_feedback):
        sent.update(poses=poses, method=method, save_path=save_path, timeout=timeout)
        on_feedback(SimpleNamespace(pose_index=0, poses_planned=12, state="sampled", poses_sampled=1,
                                    poses_skipped=0, message="tool spread 0.100 mm"))
        return SimpleNamespace(success=True, message=calibrated.summary(), poses_planned=12, poses_sampled=12,
                               poses_skipped=0, saved_path=str(path))

    monkeypatch.setattr(cli, "run_auto_calibrate", fake_run)
    assert cli.main(["--poses", "12", "--method", "shah", "--output", str(path), "--timeout", "30"]) == 0
    assert sent == {"poses": 12, "method": "shah", "save_path": str(path), "timeout": 30.0}
    out = capsys.readouterr().out
    assert "pose   1/12: sampled   sampled 1, skipped 0 (tool spread 0.100 mm)" in out
    assert "calibration succeeded: refined: 12/12 samples" in out
    assert "poses planned 12, sampled 12, skipped 0" in out
    rows = [line for line in out.splitlines() if line[:6].strip().isdigit()]
    assert len(rows) == 12 and float(rows[3].split()[1]) == pytest.approx(calibrated.translation_residuals_mm[3],
                                                                        abs=1e-3)
    x_mm = [round(float(v) * 1e3, 3) for v in calibrated.tcp_T_tool[:3, 3]]
    assert f"X = tcp_T_tool: translation {x_mm} mm" in out and "np.float64" not in out
    assert out.rstrip().endswith(f"saved to {path}")


def test_exit_codes(monkeypatch, capsys):
    assert cli.main(["--poses", "2"]) == 2
    assert "--poses must be at least 3" in capsys.readouterr().err

    def no_server(*_args):
        raise RuntimeError("no action server /calibration/auto_calibrate (is the calibration node running?)")

    monkeypatch.setattr(cli, "run_auto_calibrate", no_server)
    assert cli.main([]) == 2
    assert "calibrate: no action server" in capsys.readouterr().err

    monkeypatch.setattr(cli, "run_auto_calibrate", lambda *_args: SimpleNamespace(
        success=False, message="invalid goal: x", poses_planned=0, poses_sampled=0, poses_skipped=0,
        saved_path=""))
    assert cli.main([]) == 1
    assert "calibration FAILED: invalid goal: x" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exited:
        cli.main(["--help"])
    assert exited.value.code == 0 and "Automatic hand-eye" in capsys.readouterr().out


def test_the_default_output_is_a_per_user_data_folder_outside_the_clone(monkeypatch, capsys, tmp_path):
    """It was ./hand_eye_calibration.yaml: an untracked file inside the clone."""
    sent = []

    def fake_run(*args):
        sent.append(pathlib.Path(args[5]))
        return SimpleNamespace(success=False, message="x", poses_planned=0, poses_sampled=0, poses_skipped=0,
                               saved_path="")

    monkeypatch.setattr(cli, "run_auto_calibrate", fake_run)
    (tmp_path / "clone").mkdir()
    monkeypatch.chdir(tmp_path / "clone")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "data"))
    cli.main([])
    monkeypatch.setenv("XDG_DATA_HOME", "relative/data")  # not absolute: ignored, as the XDG spec says
    cli.main([])
    monkeypatch.delenv("XDG_DATA_HOME")
    cli.main([])
    assert [p.parent for p in sent] == [tmp_path / "data" / "keyhole-targeting" / "calibrations",
                                        *[tmp_path / "home" / ".local" / "share" / "keyhole-targeting" / "calibrations"]
                                        * 2]
    assert all(re.fullmatch(r"\d{8}-\d{6}\.yaml", p.name) for p in sent)
    out = capsys.readouterr().out
    assert all(f"saving the calibration to {p}" in out for p in sent)
    assert not list((tmp_path / "clone").iterdir())
    cli.main(["--output", "here.yaml"])
    assert sent[-1] == tmp_path / "clone" / "here.yaml"
