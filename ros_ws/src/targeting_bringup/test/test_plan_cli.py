"""scripts/plan without a graph: a bad plan is refused before anything moves, --help, the
records, the live line, the table and the exit code."""

import json
import os
import pathlib
import subprocess
import threading
import types

import pytest
import yaml

from targeting_bringup import plan_cli, plan_records
from targeting_core import contract
from targeting_core.line import LineErrors

REPO_ROOT = pathlib.Path(os.environ.get("KEYHOLE_TARGETING_ROOT", pathlib.Path(__file__).resolve().parents[4]))


def _result(status=contract.Status.CONVERGED, **fields):
    values = {field: 0.0 for field in plan_records.RESULT_FIELDS}
    values.update(status=int(status), message="ok", iterations=3, samples=40, confidence=0.95, entry_error_mm=0.2,
                  target_error_mm=0.3, angle_error_deg=0.01, depth_error_mm=-0.4, roll_deg=15.0)
    values.update(fields)
    return types.SimpleNamespace(**values)


def test_help_names_the_options(capsys):
    with pytest.raises(SystemExit) as done:
        plan_cli.main(["--help"])
    assert done.value.code == 0
    text = capsys.readouterr().out
    for option in ("--json", "--law", "--fixed-roll", "--clearance-mm"):
        assert option in text


@pytest.mark.parametrize("change, words", [
    (lambda d: d.update(frame="camera"), "frame: unknown frame 'camera'"),
    (lambda d: d["trajectories"][3].update(entry_mm=[0.0, float("nan"), 0.0]),
     "trajectory 'R-AMY': entry_mm contains NaN"),
    (lambda d: d["trajectories"][1].pop("target_mm"), "trajectory 'R-HIPP': missing field 'target_mm'"),
])
def test_bad_plan_is_refused_before_the_graph(tmp_path, capsys, change, words):
    data = yaml.safe_load(plan_cli.default_plan_path().read_text())
    change(data)
    path = tmp_path / "plan.yaml"
    path.write_text(yaml.safe_dump(data))
    assert plan_cli.main([str(path)]) == 2
    assert words in capsys.readouterr().err


@pytest.mark.parametrize("options, words", [
    (["--confidence", "2"], "--confidence: confidence must be in (0.5, 0.9999]"),
    (["--distance-tolerance-mm", "-1"], "distance_tolerance_mm must be > 0"),
    (["--angle-tolerance-deg", "200"], "angle_tolerance_deg must be < 90"),
    (["--timeout", "-5"], "--timeout must be finite and > 0 s"),
    (["--final-approach-mm", "nan"], "--final-approach-mm must be finite"),
])
def test_bad_options_are_refused_before_the_graph(monkeypatch, capsys, options, words):
    def no_graph(*_args, **_kwargs):
        raise AssertionError("the graph was reached (the robot could have moved) before the options were checked")

    monkeypatch.setattr(plan_cli, "GraphClient", no_graph)
    assert plan_cli.main(options) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1


def test_unknown_only_name_is_refused(capsys):
    assert plan_cli.main(["--only", "L-HIPP", "NOPE"]) == 2
    assert "NOPE" in capsys.readouterr().err


def test_records_table_and_exit_code(tmp_path):
    good = plan_cli.record_from_result("L-HIPP", _result(), 21.5, LineErrors(0.25, 0.4, 0.012, -0.3))
    assert good["status"] == "CONVERGED" and good["name"] == "L-HIPP" and good["time_s"] == 21.5
    assert good["true_target_error_mm"] == 0.4 and set(plan_records.RESULT_FIELDS) <= set(good)
    lost = plan_cli.record_from_result("R-HIPP", _result(contract.Status.TOOL_NOT_VISIBLE, samples=0,
                                                         message="no roll keeps the tool in view"), 9.0, None)
    failed = plan_cli.failed_record("L-AMY", contract.Status.ROBOT_FAILED, "approach move failed: x", 3.0)
    assert "true_entry_error_mm" not in lost and failed["iterations"] == 0
    assert "true 0.250/0.400 mm" in plan_cli.live_line(good)
    assert "no roll keeps the tool in view" in plan_cli.live_line(lost)
    lines = plan_cli.table([good, lost, failed])
    assert len(lines) == 6 and "1/3 trajectories CONVERGED, median 9.0 s" in lines[-1]
    assert "n/a" in lines[3] and "0.0120" in lines[2]
    assert plan_cli.exit_code([good]) == 0 and plan_cli.exit_code([good, lost]) == 1 and plan_cli.exit_code([]) == 1
    json.dumps([good, lost, failed])  # the --json records are plain JSON


def test_truth_check_of_converged_trajectories():
    within = plan_cli.record_from_result("A", _result(), 1.0, LineErrors(0.3, 0.6, 0.03, 0.0))
    far_target = plan_cli.record_from_result("B", _result(), 1.0, LineErrors(0.3, 0.85, 0.03, 0.0))
    tilted = plan_cli.record_from_result("C", _result(), 1.0, LineErrors(0.1, 0.2, 0.06, 0.0))
    lost = plan_cli.record_from_result("D", _result(contract.Status.TOOL_NOT_VISIBLE), 1.0, LineErrors(9, 9, 9, 0))
    blind = plan_cli.record_from_result("E", _result(), 1.0, None)
    check = plan_cli.truth_check([within, far_target, tilted, lost, blind])
    assert (check.converged, check.checked, len(check.outside)) == (4, 3, 2) and not check.ok
    assert check.outside[0].startswith("B: true entry 0.300 mm, target 0.850 mm")
    assert plan_cli.truth_check([within, lost]).ok


BOMB = ("frame: patient_drf\nhead: {radius_mm: 90, center_mm: [&a [lol,lol,lol,lol,lol,lol,lol,lol,lol]"
        + "".join(f", &{n} [{','.join([f'*{p}'] * 9)}]" for p, n in zip("abcde", "bcdef", strict=True))
        + "]}\ntrajectories: []\n")
"""A 278-byte plan whose head centre is 9**6 strings once its aliases are expanded (its repr: 4.3 MB)."""


def _bad_plan_file(kind: str, tmp_path) -> str:
    path = tmp_path / f"{kind}.yaml"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "zero":
        return "/dev/zero"
    elif kind == "bomb":
        path.write_text(BOMB)
    elif kind == "oversize":
        path.write_bytes(b"frame: patient_drf\n" + b"#" * (2 << 20) + b"\n")
    return str(path)


BAD_FILES = [("fifo", "not a regular file (a FIFO)"), ("zero", "not a regular file (a character device)"),
             ("bomb", "more than 100000 values with its aliases expanded"), ("oversize", "larger than 1048576 bytes")]


def _main_in_thread(argv, timeout_s=20.0):
    """plan_cli.main(argv) with a guard: a read that blocks (a FIFO) fails the test instead of hanging it."""
    outcome = []
    worker = threading.Thread(target=lambda: outcome.append(plan_cli.main(argv)), daemon=True)
    worker.start()
    worker.join(timeout_s)
    if worker.is_alive():
        if argv[0].endswith("fifo.yaml"):  # release the blocked reader
            os.close(os.open(argv[0], os.O_WRONLY | os.O_NONBLOCK))
        pytest.fail(f"scripts/plan {argv[0]} did not return within {timeout_s} s")
    return outcome[0]


@pytest.mark.parametrize("kind, words", BAD_FILES)
def test_a_bad_plan_file_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch, kind, words):
    monkeypatch.setattr(plan_cli, "GraphClient", lambda *_a, **_k: pytest.fail("the graph was reached"))
    path = _bad_plan_file(kind, tmp_path)
    assert _main_in_thread([path]) == 2
    err = capsys.readouterr().err
    assert err.startswith("plan refused: ") and words in err and err.count("\n") == 1 and len(err) < 400, err[:500]


@pytest.mark.parametrize("kind, words", [BAD_FILES[0], BAD_FILES[2]])
def test_scripts_plan_refuses_a_bad_file(tmp_path, kind, words):
    """The user's command itself: exit 2, one line on stderr, no traceback, promptly."""
    done = subprocess.run([str(REPO_ROOT / "scripts" / "plan"), _bad_plan_file(kind, tmp_path)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and done.stdout == "", (done.stdout[:500], done.stderr[:500])
    assert words in done.stderr and done.stderr.count("\n") == 1 and len(done.stderr) < 400, done.stderr[:500]


@pytest.mark.parametrize("name, words", [("L-HIPP\n| x", "trajectory 1: name must be printable"),
                                         ("R-HIPP ", "trajectory 3: name: duplicate trajectory name 'R-HIPP'")])
def test_bad_names_are_refused_on_one_line(tmp_path, capsys, name, words):
    data = yaml.safe_load(plan_cli.default_plan_path().read_text())
    data["trajectories"][0 if "\n" in name else 2]["name"] = name
    path = tmp_path / "plan.yaml"
    path.write_text(yaml.safe_dump(data))
    assert plan_cli.main([str(path)]) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1, err
