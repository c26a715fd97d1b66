"""``scripts/sweep --graph``: the paper's experimental protocol run through the node graph.

For every repeat a fresh graph is started with recording (``/lwr_sim`` with its kinematic
error and repeatability, ``/tracker_sim`` with marker noise, ``/targeting``, ``/recorder``;
:class:`targeting_bringup.graph.Graph`) on a private ROS domain, every case of the protocol
(:mod:`targeting_bringup.graph_protocol`) is run at every N^θ through one
:class:`~targeting_core.ros_client.GraphClient`, and the graph is stopped; then
:mod:`targeting_bringup.graph_report` analyses the bags.

Calibration. By default the scene's true X and Y are published on ``/calibration/hand_eye``.
Then the injected N is the only calibration error, as in the paper's error model, and the N = 0
runs measure noise and robot error alone. ``--calibration auto`` runs ``auto_calibrate`` once
per repeat instead (realistic: N then sits on top of a small estimation error).

Speed. Motions are scaled by lwr_sim's ``time_scale``, the tracker runs at
``frame_rate_hz`` and ``/targeting`` averages ``settle_samples`` frames per measurement. The
summary reports the wall time per iteration (one motion plus one measurement) against the ~3 s
of the real robot.
"""

from __future__ import annotations

import argparse
import contextlib
import pathlib
import sys
import time
from collections.abc import Iterator, Sequence

import numpy as np
from geometry_msgs.msg import PoseStamped

from targeting_bringup import graph_report
from targeting_bringup.graph import Graph
from targeting_bringup.graph_protocol import (
    Case,
    Protocol,
    build_cases,
    graph_study,
    matched_simulation,
    node_parameters,
    protocol_from_args,
)
from targeting_core import contract, domains
from targeting_core.ros_client import GoalRejected, GraphClient, GraphError
from targeting_core.ros_conversions import (
    matrix_to_pose_msg,
    matrix_to_pose_stamped,
    pose_stamped_to_matrix,
    stamp_to_seconds,
)
from targeting_interfaces.action import AutoCalibrate, IterativeTargeting, MoveToPose
from targeting_interfaces.msg import HandEyeCalibration
from targeting_study import perturbations as pert

REJECTED = "REJECTED"
"""Status of a run whose targeting goal the server did not accept (none of contract.Status)."""
TIMEOUT = "TIMEOUT"
"""Status of a run whose targeting goal gave no result within --goal-timeout (canceled)."""
INJECTED_ERROR_PARAMETER = "injected_calibration_error_deg"
"""The /targeting parameter that sets N^θ (the paper's calibration error) on the node."""
SERVER_TIMEOUT_S = 30.0
MOVE_TIMEOUT_S = 60.0
AUTO_CALIBRATE_TIMEOUT_S = 600.0


# --------------------------------------------------------------------------- progress

class GoalProgress:
    """A tqdm bar on a terminal, one line per goal otherwise (logs, tests). The time left is
    estimated from each goal's expected moves (the matched simulation's), not the goal count."""

    def __init__(self, total: int, enabled: bool, total_weight: float = 0.0) -> None:
        self.total, self.done, self.enabled = total, 0, enabled
        self.total_weight, self.done_weight = total_weight or float(total), 0.0
        self.started = time.monotonic()
        self.bar = None
        if enabled and sys.stderr.isatty():
            from tqdm import tqdm
            self.bar = tqdm(total=total, desc="graph sweep", unit="goal", file=sys.stderr, mininterval=0.5)

    def step(self, text: str, weight: float = 1.0) -> None:
        self.done += 1
        self.done_weight += weight
        elapsed = time.monotonic() - self.started
        eta = elapsed / max(self.done_weight, 1e-9) * max(self.total_weight - self.done_weight, 0.0)
        if self.bar is not None:
            self.bar.set_postfix_str(f"~{eta:.0f} s left; {text}", refresh=False)
            self.bar.update(1)
        elif self.enabled:
            print(f"[graph sweep] {self.done}/{self.total} ({elapsed:.0f} s, ~{eta:.0f} s left) {text}",
                  file=sys.stderr, flush=True)

    def note(self, text: str) -> None:
        if self.bar is not None:
            self.bar.write(f"[graph sweep] {text}", file=sys.stderr)
        elif self.enabled:
            print(f"[graph sweep] {text}", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


@contextlib.contextmanager
def private_domain() -> Iterator[int]:
    """An exclusive ROS domain (leased like the tests'), localhost only, exported to the
    environment the graph's processes inherit: the sweep's graph never meets another graph
    (a bringup, a test) on the same machine. Restores the environment on exit
    (:func:`targeting_core.domains.private_domain`)."""
    with domains.private_domain() as domain_id:
        yield domain_id


# --------------------------------------------------------------------------- one graph's requests

def true_base_T_tcp(client: GraphClient, after_s: float, timeout: float = 10.0) -> np.ndarray:
    """The simulator's true flange pose from a ground-truth message stamped after ``after_s``
    (seconds of the ROS clock): evaluation only, never for control."""
    def newer():
        msg = client.latest(PoseStamped, contract.LWR_GROUND_TRUTH_TCP_POSE)
        return msg if stamp_to_seconds(msg.header.stamp) > after_s else None

    return pose_stamped_to_matrix(client.wait_until(newer, timeout, "ground truth after the goal"),
                                  contract.LWR_BASE, contract.LWR_GROUND_TRUTH_TCP_POSE)


def publish_true_calibration(client: GraphClient, scene, subscribers: int, timeout: float = 60.0) -> None:
    """The scene's true X, Y on /calibration/hand_eye (transient-local), once ``subscribers``
    (targeting, recorder) are matched and have acknowledged it."""
    msg = HandEyeCalibration(method="scene-truth", sample_count=0)
    msg.header.stamp = client.now()
    msg.tcp_t_tool = matrix_to_pose_msg(scene.tcp_T_tool)
    msg.drf_t_base = matrix_to_pose_msg(scene.drf_T_base)
    client.publish(HandEyeCalibration, contract.CALIBRATION_HAND_EYE, msg, subscribers, timeout)


def auto_calibrate(client: GraphClient, timeout: float = AUTO_CALIBRATE_TIMEOUT_S) -> str:
    """Run /calibration/auto_calibrate; a one-line description, GraphError on failure."""
    outcome = client.send_goal(AutoCalibrate, contract.AUTO_CALIBRATE, AutoCalibrate.Goal(), timeout,
                               server_timeout=SERVER_TIMEOUT_S)
    result = outcome.result
    if not result.success:
        raise GraphError(f"calibration failed: {result.message}")
    cal = result.calibration
    return (f"{cal.method}, {cal.sample_count} samples, residual RMS {cal.translation_rms_mm:.3f} mm / "
            f"{cal.rotation_rms_deg:.4f} deg")


def move_to(client: GraphClient, base_T_tcp: np.ndarray, timeout: float = MOVE_TIMEOUT_S) -> tuple[bool, str]:
    """MoveToPose in lwr_base; ``(reached, message)``."""
    goal = MoveToPose.Goal(target=matrix_to_pose_stamped(base_T_tcp, contract.LWR_BASE, client.now()))
    result = client.send_goal(MoveToPose, contract.MOVE_TO_POSE, goal, timeout,
                              server_timeout=SERVER_TIMEOUT_S).result
    return result.status == MoveToPose.Result.REACHED, result.message


def target(client: GraphClient, loc_T_target: np.ndarray, max_iterations: int, tol_mm: float, tol_deg: float,
           gain: float, timeout: float) -> dict:
    """One IterativeTargeting goal; the client's view of its result (the bag has the rest).

    A goal the server refuses is a :data:`REJECTED` run, one without a result after
    ``timeout`` s a :data:`TIMEOUT` run (canceled); neither stops the repeat. A goal nobody
    answers (no server, lost response) fails the repeat: the graph is broken."""
    goal = IterativeTargeting.Goal(
        target=matrix_to_pose_stamped(loc_T_target, contract.LOCALIZER, client.now()),
        translation_tolerance_mm=float(tol_mm), rotation_tolerance_deg=float(tol_deg),
        max_iterations=int(max_iterations), gain=float(gain))
    accepted: list = []
    try:
        outcome = client.send_goal(IterativeTargeting, contract.ITERATIVE_TARGETING, goal, timeout,
                                   server_timeout=SERVER_TIMEOUT_S, on_accepted=accepted.append)
    except GoalRejected as exc:
        return {"goal_id": "", "status": REJECTED, "iterations": 0, "message": str(exc)}
    except GraphError:
        if not accepted:
            raise
        return {"goal_id": bytes(accepted[0].goal_id.uuid).hex(), "status": TIMEOUT, "iterations": 0,
                "message": f"no result within {timeout:.0f} s (canceled)"}
    result = outcome.result
    return {"goal_id": outcome.goal_id.hex(), "status": contract.status_name(result.status),
            "iterations": int(result.iterations), "translation_error_mm": float(result.translation_error_mm),
            "rotation_error_deg": float(result.rotation_error_deg), "message": result.message}


# --------------------------------------------------------------------------- running

def run_repeat(repeat: int, cases: Sequence[Case], protocol: Protocol, args: argparse.Namespace,
               out_dir: pathlib.Path, scene, progress: GoalProgress, weights: np.ndarray | None = None) -> dict:
    """Start the graph with recording, run every case at every N^θ once, stop the graph."""
    nodes = ["lwr_sim", "tracker_sim", "targeting"] + (["calibration"] if args.calibration == "auto" else [])
    graph = Graph(nodes=nodes, run_dir=out_dir / "runs" / f"repeat_{repeat:02d}",
                  record_dir=out_dir / "bags" / f"repeat_{repeat:02d}",
                  extra_params=node_parameters(args, repeat), log=lambda m: None)
    runs: list[dict] = []
    info = {"repeat": repeat, "bag": None, "runs": runs, "calibration": args.calibration, "error": None}
    started = time.monotonic()
    client = None
    try:
        graph.start(timeout=120.0)
        info["startup_s"] = time.monotonic() - started
        info["bag"] = str(graph.bag_path)
        client = GraphClient("graph_sweep_client", num_threads=3)
        if args.calibration == "auto":
            progress.note(f"repeat {repeat}: calibrating (auto_calibrate) ...")
            info["calibration"] = "auto: " + auto_calibrate(client)
        else:
            publish_true_calibration(client, scene, subscribers=2)
        progress.note(f"repeat {repeat}: graph up in {info['startup_s']:.1f} s, recording {graph.bag_path.name}")
        experiment_started = time.monotonic()
        for i_n, n_theta in enumerate(protocol.n_theta_deg):
            client.set_parameters("targeting", {INJECTED_ERROR_PARAMETER: float(n_theta)}, timeout=15.0)
            for i_c, case in enumerate(cases):
                graph.check_alive()
                run = {"repeat": repeat, "case": case.key, "n_theta_deg": n_theta}
                t0 = time.monotonic()
                reached, message = move_to(client, case.base_T_tcp0)
                if not reached:  # retry from the ready pose: the IK starts from the current joints
                    move_to(client, scene.ready_base_T_tcp if scene.ready_base_T_tcp is not None
                            else cases[0].base_T_tcp0)
                    reached, message = move_to(client, case.base_T_tcp0)
                run["start_move_s"] = time.monotonic() - t0
                if not reached:
                    run.update(goal_id="", status=contract.Status.ROBOT_FAILED.name, iterations=0,
                               message=f"start pose B_0 not reached: {message}", start_reached=False)
                else:
                    run["start_reached"] = True
                    run.update(target(client, case.loc_T_target, args.max_iter, args.tol_mm, args.tol_deg,
                                      args.gain, args.goal_timeout))
                run["wall_s"] = time.monotonic() - t0
                runs.append(run)
                progress.step(f"r{repeat} N={n_theta:g} {case.key}: {run['status']} {run['iterations']}",
                              float(weights[i_n, i_c]) if weights is not None else 1.0)
        info["experiment_s"] = time.monotonic() - experiment_started
    except KeyboardInterrupt:
        info["error"], info["interrupted"] = "interrupted by the user", True
        progress.note(f"repeat {repeat} interrupted: stopping the graph, then analysing what was recorded")
    except Exception as exc:  # noqa: BLE001 - a failed repeat is reported, the bag kept
        info["error"] = f"{type(exc).__name__}: {exc}"
        progress.note(f"repeat {repeat} failed: {info['error']}")
    finally:
        if client is not None:
            client.close()
        graph.stop()
    info["wall_s"] = time.monotonic() - started
    return info


def run(args: argparse.Namespace, study: pert.Study) -> int:
    """``scripts/sweep --graph`` with the checked arguments of ``scripts/sweep``: exit 0, 1 if a
    repeat failed, 2 on a bad protocol, 130 when interrupted."""
    started = time.monotonic()
    try:
        protocol = protocol_from_args(args)
    except ValueError as exc:
        print(f"sweep --graph: {exc}", file=sys.stderr)
        return 2
    from tracker_sim.scene import load_scene

    scene = load_scene()
    gstudy = graph_study(study, scene.ready_base_T_tcp)
    cases = build_cases(gstudy, protocol, scene)
    out_dir = args.out
    out_dir.mkdir(parents=True, exist_ok=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        matched = matched_simulation(cases, protocol.n_theta_deg, gstudy, scene, args.tol_mm, args.tol_deg,
                                     args.max_iter, args.gain, args.law)
    # Expected moves per goal for the time estimate: the noiseless count plus a few for noise.
    weights = np.where(matched >= 0, matched + 3.0, float(args.max_iter))
    total = len(cases) * len(protocol.n_theta_deg) * protocol.repeats
    repeats = []
    with private_domain() as domain_id:
        print(f"graph sweep: {len(cases)} cases x {len(protocol.n_theta_deg)} N^theta x {protocol.repeats} "
              f"repeat(s) = {total} targeting goals; private ROS_DOMAIN_ID {domain_id}; output {out_dir}",
              flush=True)
        progress = GoalProgress(total, not args.no_progress, float(weights.sum()) * protocol.repeats)
        try:
            for repeat in range(protocol.repeats):
                info = run_repeat(repeat, cases, protocol, args, out_dir, scene, progress, weights)
                repeats.append(info)
                if info.get("interrupted") or (info["error"] and not args.keep_going):
                    break
        finally:
            progress.close()
    graph_report.report(args, study, gstudy, protocol, cases, matched, repeats, started)
    failed = [r for r in repeats if r["error"]]
    if failed:
        print(f"sweep --graph: {len(failed)} repeat(s) failed: " + "; ".join(r["error"] for r in failed),
              file=sys.stderr)
        return 130 if any(r.get("interrupted") for r in failed) else 1
    return 0
