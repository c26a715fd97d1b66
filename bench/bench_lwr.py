"""lwr_sim: inverse-kinematics speed and success, the default true robot's error, and the
node's /joint_states rate and jitter.

IK targets: (a) calibration-like poses in the SEEG workspace (x 0.45..0.65, y +-0.15,
z 0.35..0.50 m, tilt <= 20 deg, spin +-30 deg) solved from READY, (b) 1 mm / 1 mrad
targeting corrections warm-started at the previous solution, (c) poses of random
configurations over the whole joint space solved from READY (restarts allowed).
/joint_states: the real node started with scripts/run on its own ROS domain, messages
received in this process over 10 s (3 s with --quick); jitter is the standard deviation of
the intervals between consecutive header stamps (publisher side) and arrivals (receiver side).
"""

from __future__ import annotations

import os
import pathlib
import statistics
import tempfile
import time

import numpy as np

from bench.common import Row
from lwr_sim import kinematics as kin
from targeting_core import se3

NAME = "lwr_sim"


def _time_solves(model, targets, seeds):
    times, results = [], []
    for target, seed in zip(targets, seeds, strict=True):
        start = time.perf_counter()
        result = model.inverse(target, seed)
        times.append(time.perf_counter() - start)
        results.append(result)
    return np.array(times), results


def ik_rows(quick: bool) -> list[Row]:
    nominal = kin.LwrKinematics.nominal()
    n = 300 if quick else 2000
    rows = []
    workspace = kin.sample_workspace_poses(n, seed=11)
    for _ in range(20):  # warm-up (imports, caches)
        nominal.inverse(workspace[0])
    times, results = _time_solves(nominal, workspace, [kin.READY] * n)
    ok = np.array([r.success for r in results])
    rows.append(Row(NAME, "IK median solve time, workspace poses from READY", float(np.median(times) * 1e3),
                    "ms", "< 1 ms", bool(np.median(times) < 1e-3),
                    f"{n} targets, p95 {np.percentile(times, 95) * 1e3:.2f} ms"))
    rows.append(Row(NAME, "IK success, workspace poses from READY", float(ok.mean() * 100), "%", ">= 99.5 %",
                    bool(ok.mean() >= 0.995), f"median {np.median([r.iterations for r in results]):.0f} iterations"))

    rng = np.random.default_rng(12)
    corrections = np.array([r_target @ se3.make_pose(se3.so3_exp(rng.normal(0, 1e-3, 3)), rng.normal(0, 1e-3, 3))
                            for r_target in workspace])
    seeds = [r.q for r in results]
    times, corrected = _time_solves(nominal, corrections, seeds)
    ok = np.array([r.success for r in corrected])
    rows.append(Row(NAME, "IK median solve time, 1 mm corrections (warm start)", float(np.median(times) * 1e3),
                    "ms", "< 1 ms", bool(np.median(times) < 1e-3),
                    f"success {ok.mean() * 100:.1f} %, "
                    f"median {np.median([r.iterations for r in corrected]):.0f} iterations"))

    m = 300 if quick else 1000
    margin = np.radians(2.0)
    qs = np.random.default_rng(13).uniform(nominal.lower + margin, nominal.upper - margin, (m, 7))
    times, results = _time_solves(nominal, nominal.forward(qs), [kin.READY] * m)
    ok = np.array([r.success for r in results])
    residual = max(r.translation_residual_mm for r in results if r.success)
    rows.append(Row(NAME, "IK success, random joint-space poses from READY", float(ok.mean() * 100), "%",
                    ">= 99.5 %", bool(ok.mean() >= 0.995),
                    f"{m} targets, median {np.median(times) * 1e3:.2f} ms, worst residual {residual:.1e} mm"))

    q = kin.READY + 0.1
    start = time.perf_counter()
    for _ in range(2000):
        nominal.forward(q)
    rows.append(Row(NAME, "FK time per call", (time.perf_counter() - start) / 2000 * 1e6, "us", "", None,
                    "4x4 numpy out"))
    return rows


def error_rows() -> list[Row]:
    nominal = kin.LwrKinematics.nominal()
    true_robot = kin.LwrKinematics.with_errors()  # the node's defaults: seed 7, 1.18 mm, 0.95 deg
    poses = kin.sample_workspace_poses(500, seed=21)  # not the sample the errors were sized on
    qs = np.array([nominal.inverse(p).q for p in poses])
    position_mm, angle_deg = kin.pose_difference(nominal.forward(qs), true_robot.forward(qs))
    p25, p50, p75 = np.percentile(position_mm, [25, 50, 75])
    a25, a50, a75 = np.percentile(angle_deg, [25, 50, 75])
    return [
        Row(NAME, "true vs nominal flange position error (default robot)", float(p50), "mm",
            "~1.18 mm (paper)", bool(abs(p50 - 1.18) < 0.2), f"quartiles {p25:.2f} / {p75:.2f} mm, 500 poses"),
        Row(NAME, "true vs nominal flange orientation error (default robot)", float(a50), "deg",
            "~0.95 deg (paper)", bool(abs(a50 - 0.95) < 0.1), f"quartiles {a25:.2f} / {a75:.2f} deg"),
    ]


def joint_state_rows(quick: bool) -> list[Row]:
    from sensor_msgs.msg import JointState

    from graph_harness import NodeProcess, private_domain
    from targeting_core import contract
    from targeting_core.ros_client import GraphClient
    from targeting_core.ros_conversions import stamp_to_seconds

    window = 3.0 if quick else 10.0
    with private_domain() as domain_id:
        log = pathlib.Path(tempfile.mkdtemp(prefix="bench_lwr_")) / "lwr_sim.log"
        process = NodeProcess("lwr_sim", "lwr_sim", [], dict(os.environ), log)
        try:
            process.wait_ready()
            with GraphClient("bench_lwr", domain_id=domain_id, polled=False) as client:
                arrivals: list[tuple[float, float]] = []
                client.subscribe(JointState, contract.JOINT_STATES,
                                 lambda msg: arrivals.append((time.monotonic(), stamp_to_seconds(msg.header.stamp))),
                                 100)
                client.wait_until(lambda: len(arrivals) > 50, timeout=60.0, what=f"{contract.JOINT_STATES} flowing")
                start = len(arrivals)
                time.sleep(window)  # the measurement window
                sample = arrivals[start:]
        finally:
            process.stop()
    received = np.array([a for a, _ in sample])
    stamps = np.array([s for _, s in sample])
    # Published rate from the stamps' span; messages lost on the way show as missing ones.
    rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    stamp_jitter = float(np.std(np.diff(stamps)) * 1e3)
    arrival_jitter = float(np.std(np.diff(received)) * 1e3)
    worst = float(np.max(np.diff(stamps)) * 1e3)
    return [
        Row(NAME, f"{contract.JOINT_STATES} rate (configured 100 Hz)", float(rate), "Hz", ">= 98 Hz",
            bool(rate >= 98.0),
            f"{len(stamps)} received in {window:.0f} s (stamps span {stamps[-1] - stamps[0]:.2f} s)"),
        Row(NAME, f"{contract.JOINT_STATES} jitter (header stamps)", stamp_jitter, "ms", "<= 1 ms",
            bool(stamp_jitter <= 1.0),
            f"std of intervals; worst interval {worst:.1f} ms"),
        Row(NAME, f"{contract.JOINT_STATES} jitter (arrivals)", arrival_jitter, "ms", "", None,
            f"std of arrival intervals, median {statistics.median(np.diff(received)) * 1e3:.2f} ms"),
    ]


def run(quick: bool = False) -> list[Row]:
    return ik_rows(quick) + error_rows() + joint_state_rows(quick)


if __name__ == "__main__":
    for row in run(quick=True):
        print(row)
