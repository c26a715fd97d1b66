"""The row type every benchmark returns, small timing helpers, and the targeting goals that
several benchmarks send through the graph."""

from __future__ import annotations

import dataclasses
import math
import resource
import statistics
import time
from collections.abc import Callable


@dataclasses.dataclass
class Row:
    """One measured figure. ``target`` is a human-readable goal such as '<= 0.5 s'."""

    benchmark: str
    metric: str
    value: float
    unit: str
    target: str = ""
    met: bool | None = None
    note: str = ""


def _wall_times(fn: Callable[[], object], repeat: int) -> list[float]:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return times


def best_of(fn: Callable[[], object], repeat: int = 5) -> float:
    """Smallest wall time of ``repeat`` calls (s): the least noisy estimate on a busy machine."""
    return min(_wall_times(fn, repeat))


def median_time(fn: Callable[[], object], repeat: int = 101) -> float:
    """Median wall time of ``repeat`` calls (s)."""
    return statistics.median(_wall_times(fn, repeat))


def peak_rss_mib() -> float:
    """Peak resident memory of this process so far (MiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def side_by_side(per_variant: list[list[Row]]) -> list[Row]:
    """Each metric's rows of the variants (laws, rules) next to each other."""
    return [row for metric in zip(*per_variant, strict=True) for row in metric]


def wall_time_row(benchmark: str, label: str, where: str, motion_s: float, tracker_hz: float, time_scale: float,
                  wall_s: list[float] | None = None, moves: float = 0.0, frames: float = 0.0, extra: str = "") -> Row:
    """The wall time per goal: measured through the graph (``wall_s``, motions at ``time_scale``),
    or else modelled in real time from the mean ``moves`` and ``frames`` of the ROS-free cell
    (each move ``motion_s``, the paper's motion; each frame 1 / ``tracker_hz``, the Certus')."""
    if wall_s is not None:
        return Row(benchmark, f"{label}: measured wall time per goal", statistics.mean(wall_s), "s",
                   note=f"{where}; tracker at {tracker_hz:g} Hz, motions at time_scale {time_scale:g}{extra}")
    return Row(benchmark, f"{label}: modelled real-time wall time per goal", moves * motion_s + frames / tracker_hz,
               "s", note=f"{where}; moves x {motion_s:g} s (the paper's motion) + frames / {tracker_hz:g} Hz "
                         f"(the Certus){extra}")


# --------------------------------------------------------------------------- goals through the graph

GOAL_NODES = ("lwr_sim", "tracker_sim", "targeting")


def goal_graph(run_dir, time_scale: float, tracker_hz: float, targeting: dict):
    """A graph_harness.LiveGraph of :data:`GOAL_NODES` (motions at ``time_scale``, the tracker
    at ``tracker_hz``, ``targeting``'s parameters) with the scene's true calibration stored."""
    from graph_harness import LiveGraph

    live = LiveGraph(run_dir, nodes=GOAL_NODES, extra_params={
        "lwr_sim": {"time_scale": time_scale}, "tracker_sim": {"frame_rate_hz": tracker_hz}, "targeting": targeting})
    try:
        live.publish_true_calibration()
    except BaseException:
        live.close()
        raise
    return live


def graph_goal(live, home, rng, **goal_fields) -> tuple[tuple, float]:
    """One IterativeTargeting goal a few mm and degrees from flange pose ``home``, with N^theta
    about a fresh random axis: ``((status, moves, frames, true_mm, true_deg), wall s)``, the
    true error from the simulator's ground truth."""
    from targeting_core import contract, se3
    from targeting_core.ros_conversions import matrix_to_pose_stamped
    from targeting_interfaces.action import IterativeTargeting

    client = live.client
    client.set_parameters("targeting", {"injected_calibration_error_axis": rng.normal(size=3).tolist()})
    base_T_tcp = home @ se3.make_pose(se3.axis_angle_rotation(rng.normal(size=3), math.radians(rng.uniform(1, 5))),
                                      rng.uniform(-15, 15, 3) * 1e-3)
    loc_T_target = live.scene.loc_T_tool(base_T_tcp)
    goal = IterativeTargeting.Goal(target=matrix_to_pose_stamped(loc_T_target, contract.LOCALIZER), **goal_fields)
    started = time.perf_counter()
    result = client.send_goal(IterativeTargeting, contract.ITERATIVE_TARGETING, goal, 600.0).result
    wall = time.perf_counter() - started
    true_mm, true_deg = se3.distance_mm_deg(live.scene.loc_T_tool(live.true_base_T_tcp()), loc_T_target)
    return (result.status, result.iterations, result.frames, float(true_mm), float(true_deg)), wall
