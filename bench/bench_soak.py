"""Soak: many targeting goals back to back on one graph, and what grows meanwhile.

The real graph (lwr_sim, tracker_sim, targeting and the recorder, fast motion) with the
scene's true calibration runs N goals one after the other, each to a fresh target a few mm and
degrees from where the tool is. Reported: the success rate (CONVERGED), each node's resident
memory and thread count after the first decile of goals (the warm-up: caches, the middleware's
buffers, the executors' worker threads, which start as they are first needed) and at the end,
and the goal latency of the first decile against the last (a leak of time: queues, histories
or timers that grow with the goals served), and each node's growth over the second half of the
goals (:data:`SECOND_HALF_GROWTH_MIB`).
"""

from __future__ import annotations

import math
import statistics
import tempfile
import time

import numpy as np

from bench.common import Row

GOALS = 1000
QUICK_GOALS = 40
SECOND_HALF_GROWTH_MIB = 2.0
"""A node may grow at most this much over the second half of the goals (leaks show there: the
warm-up is long over)."""
TIME_SCALE = 0.02
NODES = ("lwr_sim", "tracker_sim", "targeting", "recorder")


def proc_status(pid: int) -> tuple[float, int]:
    """(resident memory [MiB], threads) of a process, from /proc."""
    fields = {}
    with open(f"/proc/{pid}/status") as handle:
        for line in handle:
            key, _, value = line.partition(":")
            fields[key] = value.split()
    return int(fields["VmRSS"][0]) / 1024.0, int(fields["Threads"][0])


def run(quick: bool = False) -> list[Row]:
    from graph_harness import LiveGraph
    from targeting_core import contract, se3
    from targeting_core.contract import Status
    from targeting_core.ros_conversions import matrix_to_pose_stamped
    from targeting_interfaces.action import IterativeTargeting

    goals = QUICK_GOALS if quick else GOALS
    rng = np.random.default_rng(2014)
    statuses, latencies, samples, failures = [], [], {}, []
    with tempfile.TemporaryDirectory() as run_dir, LiveGraph(
            f"{run_dir}/run", nodes=NODES[:3], record_dir=f"{run_dir}/bags", client_name="bench_soak",
            extra_params={"lwr_sim": {"time_scale": TIME_SCALE}, "targeting": {"default_law": "paper"}}) as live:
        pids = {name: live.graph.processes[name].pid for name in NODES}
        live.publish_true_calibration()
        home = live.true_base_T_tcp(20.0)
        for i in range(goals):
            if i == goals // 10:
                samples["warm"] = {name: proc_status(pid) for name, pid in pids.items()}
            if i == goals // 2:
                samples["half"] = {name: proc_status(pid) for name, pid in pids.items()}
            # Targets wander around home, never far from it: every goal a few mm and degrees.
            offset = se3.make_pose(se3.axis_angle_rotation(rng.normal(size=3), math.radians(rng.uniform(1.0, 3.0))),
                                   rng.uniform(-15.0, 15.0, 3) * 1e-3)
            target = live.scene.loc_T_tool(home @ offset)
            started = time.perf_counter()
            goal = IterativeTargeting.Goal(target=matrix_to_pose_stamped(target, contract.LOCALIZER))
            result = live.client.send_goal(IterativeTargeting, contract.ITERATIVE_TARGETING, goal, timeout=120.0).result
            latencies.append(time.perf_counter() - started)
            statuses.append(result.status)
            if result.status != Status.CONVERGED:
                failures.append(f"{Status(result.status).name}: {result.message}")
        samples["end"] = {name: proc_status(pid) for name, pid in pids.items()}
        live.graph.check_alive()

    decile = max(1, goals // 10)
    first, last = statistics.median(latencies[:decile]), statistics.median(latencies[-decile:])
    converged = sum(s == Status.CONVERGED for s in statuses) / goals
    rows = [
        Row("soak", f"goals CONVERGED of {goals} back to back", converged * 100, "%", target=">= 99 %",
            met=converged >= 0.99, note=f"time_scale {TIME_SCALE}; others: {' | '.join(failures) or 'none'}"),
        Row("soak", "goal latency, first decile median", first, "s"),
        Row("soak", "goal latency, last decile median", last, "s"),
        Row("soak", "latency drift, last / first decile", last / first, "x", target="<= 1.2", met=last / first <= 1.2,
            note=f"{decile} goals per decile; wall time, on a machine that may be busy"),
    ]
    for name in NODES:
        (rss_warm, threads_warm), (rss_end, threads_end) = samples["warm"][name], samples["end"][name]
        per_100 = (rss_end - rss_warm) / (goals - goals // 10) * 100
        rows.append(Row("soak", f"{name} RSS growth per 100 goals after warm-up", per_100, "MiB",
                        target="<= 5 MiB", met=per_100 <= 5.0,
                        note=f"{rss_warm:.1f} -> {rss_end:.1f} MiB over {goals - goals // 10} goals"))
        rss_half = samples["half"][name][0]
        rows.append(Row("soak", f"{name} RSS growth over the second half", rss_end - rss_half, "MiB",
                        target=f"<= {SECOND_HALF_GROWTH_MIB:g} MiB", met=rss_end - rss_half <= SECOND_HALF_GROWTH_MIB,
                        note=f"{rss_half:.1f} -> {rss_end:.1f} MiB over {goals - goals // 2} goals"))
        rows.append(Row("soak", f"{name} thread growth after warm-up", threads_end - threads_warm, "threads",
                        target="0", met=threads_end == threads_warm, note=f"{threads_warm} -> {threads_end}"))
    return rows
