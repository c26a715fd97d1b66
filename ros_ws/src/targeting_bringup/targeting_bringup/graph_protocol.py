"""The paper's experimental protocol for ``scripts/sweep --graph``: grid, cases, node settings (ROS-free).

Comparetti et al. (2014) ran their robot experiments on a coarser grid than their simulation
(Table 2, "experiments" column): N^θ from 0° to 60° in 10° steps, B_0^θ and T^θ in 6° steps up
to 60°, B_0^d and T^d in 15 mm steps up to 150 mm, one perturbation at a time. This module
turns the command line into that grid (:class:`Protocol`) and the grid into robot poses
(:class:`Case`); :mod:`targeting_bringup.graph_runner` runs it through the graph and
:mod:`targeting_bringup.graph_report` analyses the bags.

Per case and repeat: the robot is moved to the perturbed start pose B_0 (MoveToPose in
``lwr_base``), N^θ is set on ``/targeting`` (``injected_calibration_error_deg``), and one
IterativeTargeting goal is sent to the perturbed target T, given in the localizer frame as
``loc_T_drf @ drf_T_base @ base_T_tcp_target @ tcp_T_tool`` from the scene's ground truth.

Geometry. The nominal poses, the perturbation axes and N's axis are those of
``scripts/sweep --paper``'s study (default ``--study scene``), applied to the flange. One
change is needed on the real cell: the study's "tool down" flange orientation is the LWR's
ready orientation rolled by 180° about the flange axis, which with this scene's true X turns
the tool DRF's markers away from the tracker. Both nominal poses are therefore rolled by the
same flange rotation onto the ready orientation (:func:`graph_study`). Cases whose start or
target pose hides the tool are run anyway and end TOOL_NOT_VISIBLE, as they did in the paper
for T^θ ≥ 42°. Any other failure is also recorded as a data point, with its status.

The noiseless counterpart. :func:`matched_simulation` starts from the graph's own start
residual (the rolled poses, the scene's true X); since X drops out of the law
(``R_{j+1} = (N R_j N⁻¹)⁻¹ R_j``), it is the graph's case-by-case noise-free counterpart.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from targeting_core import contract, se3, sweep
from targeting_study import perturbations as pert
from targeting_study.study import positive

PAPER_EXPERIMENT = {
    "n_theta_max_deg": 50.0,
    "iterations_at_max": 40.0,
    "t_theta_visible_below_deg": 42.0,
    "text": ("experiments (LWR 4+, Optotrak Certus): N^theta_MAX = 50 deg for every B_0 and T "
             "variation; about 40 iterations at N^theta = 50 deg, independent of B_0 and T; "
             "markers not visible for T^theta >= 42 deg (paper section 4, Figures 3-4)"),
}
"""What the paper's robot experiments found."""
REAL_SECONDS_PER_ITERATION = 3.0
"""The paper's robot: about 3 s per corrective motion and measurement."""

NOMINAL = "nominal"
"""The key of the unperturbed case (B_0 and T at the study's nominal poses)."""
CONVERGED = contract.Status.CONVERGED.name
CONVERGENCE_FAILURES = (contract.Status.MAX_ITERATIONS.name, contract.Status.DIVERGED.name)
"""Statuses that mean the law itself did not converge (as opposed to losing sight or reach)."""
GEOMETRY_FAILURES = (contract.Status.TOOL_NOT_VISIBLE.name, contract.Status.ROBOT_FAILED.name)
"""Statuses that mean the cell's geometry stopped the run: tool out of view, robot out of reach."""

# Speed settings, every one a command-line option: motions 100x faster than real time, and 30
# frames at 400 Hz (75 ms) per measurement where the node's own default is contract.SETTLE_SAMPLES.
DEFAULT_TIME_SCALE = 0.01
DEFAULT_FRAME_RATE_HZ = 400.0
DEFAULT_SETTLE_SAMPLES = 30
DEFAULT_REPEATS = 3
DEFAULT_GOAL_TIMEOUT_S = 300.0

QUICK = {"n_theta": (0.0, 30.0, 50.0), "theta": (30.0, 60.0), "d": (150.0,), "repeats": 2}
"""``--quick``: a subset of the experiment grid that runs in a few minutes."""

ANALYSIS_TOPICS = (contract.TARGETING_ITERATION, contract.TARGETING_RESULT, contract.LWR_GROUND_TRUTH_TCP_POSE,
                   contract.LWR_TCP_POSE, contract.CALIBRATION_HAND_EYE,
                   contract.action_status_topic(contract.ITERATIVE_TARGETING),
                   contract.action_status_topic(contract.MOVE_TO_POSE))
"""What the recorder keeps: everything the bag analysis reads, plus the robot's reported pose
and the action status streams. ``--record-all`` adds the 400 Hz tracker streams."""


# --------------------------------------------------------------------------- arguments

def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--graph`` and its options, added to ``scripts/sweep``'s parser."""
    g = parser.add_argument_group(
        "graph experiment (--graph)",
        "the paper's experimental protocol (Table 2, 'experiments' column) through the "
        "node graph with tracker noise and robot error, recorded and analysed from the bags; "
        f"--quick runs N^theta {' '.join(f'{v:g}' for v in QUICK['n_theta'])} deg, perturbations "
        f"{' '.join(f'{v:g}' for v in QUICK['theta'])} deg / {' '.join(f'{v:g}' for v in QUICK['d'])} mm, "
        f"{QUICK['repeats']} repeats")
    g.add_argument("--graph", action="store_true",
                   help="run the graph experiment instead of the batch study (needs ROS; starts its own "
                        "graph for every repeat on a private ROS domain); writes report.html too")
    g.add_argument("--repeats", type=int, help=f"runs of every case, each on a freshly started graph "
                   f"with its own noise seeds (default {DEFAULT_REPEATS}; --quick: {QUICK['repeats']})")
    g.add_argument("--n-theta", type=float, nargs="+", metavar="DEG",
                   help="N^theta values [deg] (default: 0 to 60 by 10, Table 2 experiments)")
    g.add_argument("--theta-values", type=float, nargs="*", metavar="DEG",
                   help="B_0^theta / T^theta values [deg] besides the nominal 0 (default: 6 to 60 by 6)")
    g.add_argument("--d-values", type=float, nargs="*", metavar="MM",
                   help="B_0^d / T^d values [mm] besides the nominal 0 (default: 15 to 150 by 15)")
    g.add_argument("--parameters", nargs="+", choices=pert.PERTURBATIONS, metavar="P",
                   help=f"perturbations to vary (default all: {' '.join(pert.PERTURBATIONS)})")
    g.add_argument("--time-scale", type=positive, default=DEFAULT_TIME_SCALE,
                   help="lwr_sim motion time multiplier (default: %(default)s; 1 = real time)")
    g.add_argument("--frame-rate", type=positive, default=DEFAULT_FRAME_RATE_HZ,
                   help="tracker frame rate [Hz] (default: %(default)s)")
    g.add_argument("--settle-samples", type=int, default=DEFAULT_SETTLE_SAMPLES,
                   help="tracker frames /targeting averages per measurement (default: %(default)s; "
                        f"the node's own default: {contract.SETTLE_SAMPLES})")
    g.add_argument("--calibration", choices=("truth", "auto"), default="truth",
                   help=f"'truth' (default): publish the scene's true X, Y on {contract.CALIBRATION_HAND_EYE} "
                        f"so N is the only calibration error; 'auto': run {contract.AUTO_CALIBRATE} once per repeat")
    g.add_argument("--node-limits", action="store_true",
                   help="keep /targeting's per-move clamps (50 mm / 20 deg) and its safety envelope "
                        "(30 mm / 20 deg); by default they are lifted so the graph runs the paper's law "
                        "unclamped, like the simulation")
    g.add_argument("--goal-timeout", type=positive, default=DEFAULT_GOAL_TIMEOUT_S,
                   help="give up on one targeting goal after this many seconds (default: %(default)s)")
    g.add_argument("--record-all", action="store_true",
                   help="record every topic, including the tracker's pose streams (default: the "
                        "topics the analysis reads)")
    g.add_argument("--keep-going", action="store_true",
                   help="if a repeat's graph fails, go on with the next repeat instead of stopping")


@dataclasses.dataclass(frozen=True)
class Protocol:
    """The graph experiment's grid."""

    n_theta_deg: tuple[float, ...]
    values: dict                    # parameter -> tuple of non-zero values
    repeats: int
    quick: bool

    def to_dict(self) -> dict:
        return {"n_theta_deg": list(self.n_theta_deg), "values": {k: list(v) for k, v in self.values.items()},
                "repeats": self.repeats, "quick": self.quick,
                "table2_experiment_steps": {k: pert.TABLE2[k].experiment_step for k in pert.TABLE2}}


def protocol_from_args(args: argparse.Namespace) -> Protocol:
    """Table 2's experiment grid (or the ``--quick`` subset) with the command-line overrides;
    ValueError on a negative or non-finite value, fewer than one repeat or settle sample."""
    def experiment(key):
        r = pert.TABLE2[key]
        return tuple(float(v) for v in r.values(r.experiment_step))

    quick = bool(args.quick)
    n_theta = tuple(args.n_theta) if args.n_theta else (QUICK["n_theta"] if quick else experiment("N_theta"))
    theta = tuple(args.theta_values) if args.theta_values is not None else (
        QUICK["theta"] if quick else experiment("B0_theta"))
    dist = tuple(args.d_values) if args.d_values is not None else (QUICK["d"] if quick else experiment("B0_d"))
    parameters = args.parameters or list(pert.PERTURBATIONS)
    values = {}
    for key in parameters:
        chosen = theta if key.endswith("theta") else dist
        values[key] = tuple(sorted({float(v) for v in chosen if v != 0.0}))
    repeats = args.repeats if args.repeats is not None else (QUICK["repeats"] if quick else DEFAULT_REPEATS)
    for v in n_theta + theta + dist:
        if not math.isfinite(v) or v < 0:
            raise ValueError(f"grid values must be finite and >= 0, got {v}")
    if repeats < 1:
        raise ValueError("--repeats must be >= 1")
    if args.settle_samples < 1:
        raise ValueError("--settle-samples must be >= 1")
    return Protocol(tuple(sorted(set(float(v) for v in n_theta))), values, int(repeats), quick)


def node_parameters(args: argparse.Namespace, repeat: int) -> dict:
    """Per-node parameters of one repeat: speed settings, seeds, recorder topics."""
    seed = int(args.seed) * 1000 + repeat
    params = {
        "lwr_sim": {"time_scale": float(args.time_scale), "repeatability_seed": seed + 11},
        "tracker_sim": {"frame_rate_hz": float(args.frame_rate), "seed": seed + 1},
        "targeting": {"settle_samples": int(args.settle_samples), "tool_pose_timeout": 3.0,
                      "robot_state_timeout": 3.0, "motion_timeout": 60.0,
                      # the paper's experiment runs the paper's law unless --law adaptive
                      "default_law": getattr(args, "law", contract.Law.PAPER.label)},
        "recorder": {"seed": f"tracker_sim {seed + 1}, lwr_sim repeatability {seed + 11}",
                     "flush_period": 1.0},
    }
    if not args.node_limits:  # the paper's experiment: no per-move clamp, no safety envelope
        params["targeting"].update(max_correction_mm=1000.0, max_correction_deg=180.0,
                                   envelope_mm=10000.0, envelope_deg=180.0)
    if not args.record_all:
        params["recorder"]["topics"] = list(ANALYSIS_TOPICS)
    return params


# --------------------------------------------------------------------------- cases

@dataclasses.dataclass
class Case:
    """One B_0 / T setting of the protocol (run at every N^θ and repeat)."""

    key: str
    parameter: str                  # NOMINAL or one of pert.PERTURBATIONS
    value: float
    base_T_tcp0: np.ndarray         # perturbed start flange pose in lwr_base [m]
    base_T_tcp_target: np.ndarray   # perturbed target flange pose in lwr_base [m]
    loc_T_target: np.ndarray        # target tool pose in the localizer frame [m]
    visible_start: bool             # tool seen by the tracker at B_0 (true robot ~ nominal)
    visible_target: bool            # tool seen by the tracker at T
    reachable_start: bool           # nominal inverse kinematics finds B_0 (1 deg inside the limits)
    reachable_target: bool          # ... and T
    start_mm: float                 # start residual |t(R_0)| [mm]
    start_deg: float                # start residual angle(R_0) [deg]

    @property
    def unit(self) -> str:
        return pert.TABLE2[self.parameter].unit if self.parameter in pert.TABLE2 else ""

    @property
    def feasible(self) -> bool:
        """The start and the target can be seen and reached (the run may still leave them)."""
        return self.visible_start and self.visible_target and self.reachable_start and self.reachable_target


def graph_study(study: pert.Study, ready_base_T_tcp: np.ndarray | None) -> pert.Study:
    """The study with both nominal flange poses rolled onto the robot's ready orientation.

    Right-multiplying a rotation leaves positions and the base-frame perturbations unchanged
    (they act on the left), so only the flange's roll about its own axis changes."""
    if ready_base_T_tcp is None:
        return study
    roll = se3.make_pose(study.base_T_tcp0[:3, :3].T @ np.asarray(ready_base_T_tcp)[:3, :3])
    with np.errstate(divide="ignore", invalid="ignore"):  # a 180 deg roll: w = 0 in se3's unused branch
        roll_deg = float(se3.rotation_angle_deg(roll))
    if roll_deg < 1e-6:
        return study
    return study.replace(
        name=study.name + "+ready-roll",
        description=study.description + f"; both nominal flange poses rolled by "
                    f"{roll_deg:.1f} deg about the flange axis onto the LWR's ready "
                    "orientation so the tool DRF faces the tracker",
        base_T_tcp0=se3.normalize_pose(study.base_T_tcp0 @ roll),
        loc_T_target=se3.normalize_pose(study.loc_T_target @ roll))


def mm_to_m(pose_mm: np.ndarray) -> np.ndarray:
    """A copy of a pose (or a batch) with its translation turned from mm into m."""
    pose = np.array(pose_mm, dtype=float)
    pose[..., :3, 3] *= 1e-3
    return pose


def build_cases(study: pert.Study, protocol: Protocol, scene) -> list[Case]:
    """The nominal case (once) and every perturbation value, one at a time; visibility from
    the scene's tracker model, reach from the nominal inverse kinematics."""
    from lwr_sim.kinematics import LwrKinematics
    from tracker_sim.optotrak import Optotrak

    tracker = Optotrak(scene.bodies, scene.tracker, seed=0)
    robot = LwrKinematics.nominal()

    def visible(base_T_tcp):
        return bool(tracker.measure(scene.true_body_poses(base_T_tcp))[1].visible)

    def reachable(base_T_tcp):
        return bool(robot.inverse(base_T_tcp, limit_margin_deg=1.0).success)

    entries = [(NOMINAL, 0.0, study.base_T_tcp0, study.loc_T_target)]
    for key, values in protocol.values.items():
        if values:
            b0, tg = study.poses(key, np.asarray(values))
            entries += [(key, float(v), b, t) for v, b, t in zip(values, b0, tg, strict=True)]
    cases = []
    for key, value, b0_mm, tg_mm in entries:
        b0, tg = mm_to_m(b0_mm), mm_to_m(tg_mm)
        loc_T_target = scene.loc_T_drf @ scene.drf_T_base @ tg @ scene.tcp_T_tool
        start_mm, start_deg = se3.distance_mm_deg(b0 @ scene.tcp_T_tool, tg @ scene.tcp_T_tool)
        name = NOMINAL if key == NOMINAL else f"{key}={value:g}"
        cases.append(Case(name, key, value, b0, tg, loc_T_target, visible(b0), visible(tg),
                          reachable(b0), reachable(tg), float(start_mm), float(start_deg)))
    return cases


def matched_simulation(cases: Sequence[Case], n_theta_deg: Sequence[float], study: pert.Study, scene,
                       tol_mm: float, tol_deg: float, max_iter: int, gain: float,
                       law: str = contract.Law.PAPER.label) -> np.ndarray:
    """Noiseless iterations ``(n_theta, cases)`` of ``law`` from each graph case's own start
    residual (tool poses ``B_0 X`` and ``T X``; X drops out of the law), −1 if not converged."""
    bases, targets = [], []
    for case in cases:
        for pose, out in ((case.base_T_tcp0, bases), (case.base_T_tcp_target, targets)):
            base_T_tool_mm = pose @ scene.tcp_T_tool
            base_T_tool_mm[:3, 3] *= 1e3
            out.append(base_T_tool_mm)
    n_pose = pert.calibration_error(np.asarray(n_theta_deg, float), study.n_axis)
    return sweep.simulate(np.stack(bases)[None], np.stack(targets)[None], n_pose[:, None],
                          tol_mm, tol_deg, max_iter, gain, law=law)
