"""``scripts/calibrate``: run /calibration/auto_calibrate on the running graph, print progress,
a per-sample residual table and where the calibration was saved.

Exit code 0 when the calibration succeeded, 1 when it failed, 2 for bad arguments or no server.
"""

from __future__ import annotations

import argparse
import datetime
import os
import pathlib
import sys
import time

from calibration import solvers, storage


def default_output(now: datetime.datetime | None = None) -> pathlib.Path:
    """Where a calibration is saved without ``--output``: the user's data folder
    (``$XDG_DATA_HOME``, else ``~/.local/share``), ``keyhole-targeting/calibrations/<time>.yaml``
    — outside any clone, one file per run."""
    data_home = os.environ.get("XDG_DATA_HOME", "")
    base = pathlib.Path(data_home) if os.path.isabs(data_home) else pathlib.Path.home() / ".local" / "share"
    stamp = (now or datetime.datetime.now()).strftime("%Y%m%d-%H%M%S")
    return base / "keyhole-targeting" / "calibrations" / f"{stamp}.yaml"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="scripts/calibrate",
        description="Automatic hand-eye / robot-world calibration on the running graph: the "
                    "/calibration node moves the robot through a planned set of poses around the "
                    "current one, samples the tracker at each, solves AX = YB and publishes the "
                    "result on /calibration/hand_eye. Prints a residual table and the saved file.")
    parser.add_argument("--poses", type=int, default=0, help="poses to plan (default: the node's, 20)")
    parser.add_argument("--rotation-deg", type=float, default=0.0,
                        help="rotation amplitude about the flange [deg] (default: the node's, 25)")
    parser.add_argument("--translation-mm", type=float, default=0.0,
                        help="translation amplitude per axis [mm] (default: the node's, 100)")
    parser.add_argument("--method", default="", choices=("",) + solvers.METHODS,
                        help="solver (default: the node's, 'refined')")
    parser.add_argument("--seed", type=int, default=0, help="seed of the pose plan (default: the node's)")
    parser.add_argument("--output", default=None,
                        help="where the node saves the calibration YAML (default: $XDG_DATA_HOME or "
                             "~/.local/share, keyhole-targeting/calibrations/<date>-<time>.yaml)")
    parser.add_argument("--timeout", type=float, default=1800.0, help="give up after this many seconds (default 1800)")
    parser.add_argument("--server-timeout", type=float, default=10.0,
                        help="wait this long for the /calibration node (default 10 s)")
    return parser


def run_auto_calibrate(poses=0, rotation_deg=0.0, translation_mm=0.0, method="", seed=0, save_path="",
                       timeout=1800.0, server_timeout=10.0, on_feedback=None):
    """Send one AutoCalibrate goal and block until its result (GraphError: no server, rejected,
    or no result within ``timeout`` s, the goal then canceled)."""
    from targeting_core import contract
    from targeting_core.ros_client import GraphClient
    from targeting_interfaces.action import AutoCalibrate

    goal = AutoCalibrate.Goal(pose_count=int(poses), rotation_range_deg=float(rotation_deg),
                              translation_range_mm=float(translation_mm), method=method,
                              seed=int(seed), save_path=save_path)
    with GraphClient("calibrate_client", num_threads=2) as client:
        outcome = client.send_goal(AutoCalibrate, contract.AUTO_CALIBRATE, goal, timeout,
                                   server_timeout=server_timeout, on_feedback=on_feedback)
    return outcome.result


def _mm(a_T_b) -> list[float]:
    """The translation of a pose in mm, rounded, as plain floats (they print as numbers)."""
    return [round(float(v) * 1e3, 3) for v in a_T_b[:3, 3]]


def residual_table(path: str | pathlib.Path) -> str:
    """Per-sample residual table of a saved calibration file."""
    calibration, samples = storage.load(path)
    if calibration is None:
        return "(no calibration in file)"
    rejected = set(calibration.rejected_samples)
    lines = [f"{'sample':>6}  {'translation mm':>14}  {'rotation deg':>12}  {'tool spread mm':>14}  note",
             f"{'-' * 6}  {'-' * 14}  {'-' * 12}  {'-' * 14}  ----"]
    residuals = zip(calibration.translation_residuals_mm, calibration.rotation_residuals_deg, strict=True)
    for i, (t_mm, r_deg) in enumerate(residuals):
        spread = samples[i].tool_spread_mm if i < len(samples) else float("nan")
        lines.append(f"{i:6d}  {t_mm:14.3f}  {r_deg:12.4f}  {spread:14.3f}  {'rejected' if i in rejected else ''}")
    c = calibration
    lines += ["",
              f"method {c.method}, {c.sample_count} samples used, {len(rejected)} rejected, "
              f"condition score {c.condition_score:.2f}",
              f"RMS residual {c.translation_rms_mm:.3f} mm / {c.rotation_rms_deg:.4f} deg",
              f"X = tcp_T_tool: translation {_mm(c.tcp_T_tool)} mm, "
              f"1-sigma {c.tcp_T_tool_translation_std_mm:.3f} mm / {c.tcp_T_tool_rotation_std_deg:.4f} deg",
              f"Y = drf_T_base: translation {_mm(c.drf_T_base)} mm, "
              f"1-sigma {c.drf_T_base_translation_std_mm:.3f} mm / {c.drf_T_base_rotation_std_deg:.4f} deg"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.poses and args.poses < 3:
        print("calibrate: --poses must be at least 3", file=sys.stderr)
        return 2
    output = str(pathlib.Path(args.output).expanduser().resolve() if args.output else default_output())
    print(f"saving the calibration to {output}", flush=True)
    start = time.monotonic()

    def on_feedback(fb):
        extra = f" ({fb.message})" if fb.message else ""
        print(f"[{time.monotonic() - start:6.1f} s] pose {fb.pose_index + 1:3d}/{fb.poses_planned}: {fb.state:9s} "
              f"sampled {fb.poses_sampled}, skipped {fb.poses_skipped}{extra}", flush=True)

    try:
        result = run_auto_calibrate(args.poses, args.rotation_deg, args.translation_mm, args.method, args.seed,
                                    output, args.timeout, args.server_timeout, on_feedback)
    except RuntimeError as exc:
        print(f"calibrate: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    print()
    print(("calibration succeeded: " if result.success else "calibration FAILED: ") + result.message)
    print(f"poses planned {result.poses_planned}, sampled {result.poses_sampled}, skipped {result.poses_skipped}")
    if result.saved_path:
        print()
        print(residual_table(result.saved_path))
        print()
        print(f"saved to {result.saved_path}")
    return 0 if result.success else 1


if __name__ == "__main__":
    sys.exit(main())
