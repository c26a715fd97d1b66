"""The graph contract, owned once: frames, topics, actions, services, QoS kinds, statuses and
defaults (``docs/design.md`` §"Graph contract"). ROS-free: plain strings and numbers, so the
nodes, the clients, the recorder, the analysis and the batch tools import the same names.

Type names are the ROS 2 ``pkg/msg/Type`` strings a bag stores; the ROS glue turns QoS kinds
into rclpy profiles (:func:`targeting_core.ros_node.qos_profile`) and the recorder into
rosbags records (:func:`targeting_bag.topics.rosbags_qos`).
"""

from __future__ import annotations

import dataclasses
import enum
import math

# ---------------------------------------------------------------------------------- frames

LOCALIZER = "localizer"
"""The tracker's own frame ("World" in the paper)."""
BASE_DRF = "base_drf"
"""The DRF fixed to the robot base."""
TOOL = "tool"
"""The DRF on the end effector; the tool frame coincides with it."""
LWR_BASE = "lwr_base"
"""The robot's internal base frame."""
LWR_TCP = "lwr_tcp"
"""The robot's tool centre point (flange)."""
TARGET = "target"
"""The planned tool pose."""
PATIENT_DRF = "patient_drf"
"""The DRF fixed to the head clamp (the patient reference)."""
TIP = "tip"
"""The guide's tip on the tool, z along the guide."""
TOOL_MODEL = "tool_model"
"""Where the robot believes the tool is: ``lwr_tcp`` through X̂."""
IMAGE = "image"
"""The planning image space (CT/MRI scanner coordinates, LPS; mm in files), as Slicer stores points."""
POINTER = "pointer"
"""The DRF of the hand-held tracked pointer (stylus)."""
POINTER_TIP = "pointer_tip"
"""The pointer's tip (origin only; found by pivot calibration)."""

# ------------------------------------------------------------------------------ OpenIGTLink

IGTL_DEFAULT_PORT = 18944
"""PlusServer's default OpenIGTLink port: where /igtl_tracker connects by default."""
IGTL_SERVER_PORT = 18945
"""/igtl_server's default port (next to PLUS's, so both can run on one machine)."""
IGTL_TRANSFORM_NAMES = {BASE_DRF: "BaseToTracker", TOOL: "ToolToTracker", PATIENT_DRF: "PatientToTracker",
                        POINTER: "PointerToTracker"}
"""The TRANSFORM device names (PLUS's ``<From>To<To>``, 4x4 in mm) of the tracked bodies in ``localizer``."""
IGTL_GUIDE_TIP_TO_IMAGE = "GuideTipToImage"
"""/igtl_server: the guide's tip (frame ``tip``) in ``image`` [mm], while a registration is in force."""
IGTL_TARGET_TO_TRACKER = "TargetToTracker"
"""/igtl_server: the running goal's target pose (frame ``target``) in ``localizer`` [mm]."""

# ---------------------------------------------------------------------------------- topics

TRACKER_BASE_DRF_POSE = "/tracker/base_drf/pose"
TRACKER_TOOL_POSE = "/tracker/tool/pose"
TRACKER_STATUS = "/tracker/status"
JOINT_STATES = "/joint_states"
LWR_TCP_POSE = "/lwr/tcp_pose"
LWR_GROUND_TRUTH_TCP_POSE = "/lwr/ground_truth/tcp_pose"
CALIBRATION_HAND_EYE = "/calibration/hand_eye"
TARGETING_ITERATION = "/targeting/iteration"
TARGETING_RESULT = "/targeting/result"
TRACKER_PATIENT_DRF_POSE = "/tracker/patient_drf/pose"
TF = "/tf"
TF_STATIC = "/tf_static"
ROBOT_DESCRIPTION = "/robot_description"
"""The URDF (std_msgs/String), from lwr_sim."""
TRACKER_POINTER_POSE = "/tracker/pointer/pose"
REGISTRATION_RESULT = "/registration/result"
"""The image-to-patient registration in force (RegistrationResult, transient local)."""
MARKERS = "/targeting/markers"
"""visualization_msgs/MarkerArray: the plan, the head phantom, the tracker's volume, the guide axis."""

# -------------------------------------------------------------------- actions and services

MOVE_TO_POSE = "/lwr/move_to_pose"
ITERATIVE_TARGETING = "/targeting/iterative_targeting"
AUTO_CALIBRATE = "/calibration/auto_calibrate"
CALIBRATION_ADD_SAMPLE = "/calibration/add_sample"
CALIBRATION_COMPUTE = "/calibration/compute"
CALIBRATION_SAVE = "/calibration/save"
CALIBRATION_LOAD = "/calibration/load"
ALIGN_TRAJECTORY = "/targeting/align_trajectory"
CHECK_REACH = "/lwr/check_reach"
"""Inverse kinematics on the nominal model for candidate flange poses, no motion."""
LWR_CLAIM_ARM = "/lwr/claim_arm"
"""Claim the arm for a sequence of motions (ClaimArm): other owners' MoveToPose goals end BUSY."""
LWR_FOLLOW_JOINT_TRAJECTORY = "/lwr/joint_trajectory_controller/follow_joint_trajectory"
"""control_msgs/action/FollowJointTrajectory over lwr_joint_1..7 (joint_trajectory_controller semantics)."""
LBR_FOLLOW_JOINT_TRAJECTORY = "/lbr/joint_trajectory_controller/follow_joint_trajectory"
"""A KUKA LBR's FollowJointTrajectory under lbr_fri_ros2_stack (robot_bridge's ``trajectory_action`` there)."""
LBR_JOINT_NAMES = tuple(f"lbr_A{i}" for i in range(1, 8))
"""The LBR's joints under lbr_fri_ros2_stack, base to flange."""
LBR_JOINT_STATES = "/lbr/joint_states"
"""The LBR's sensor_msgs/JointState under lbr_fri_ros2_stack (robot_bridge's ``joint_states_topic``)."""
LBR_ROBOT_DESCRIPTION = "/lbr/robot_description"
"""The LBR's URDF under lbr_fri_ros2_stack (robot_bridge's ``robot_description_topic``)."""
REGISTRATION_PIVOT_CALIBRATE = "/registration/pivot_calibrate"
"""Pivot calibration of the pointer (PivotCalibrate): the tip in ``pointer`` from a pivoting motion."""
REGISTRATION_TOUCH = "/registration/touch"
"""One fiducial touched with the pointer (TouchFiducial): its place in ``patient_drf``."""
REGISTRATION_COMPUTE = "/registration/compute"
"""Paired-point registration of the touched fiducials to their image places (ComputeRegistration)."""

ACTIONS = (MOVE_TO_POSE, ITERATIVE_TARGETING, AUTO_CALIBRATE, ALIGN_TRAJECTORY, REGISTRATION_PIVOT_CALIBRATE)
SERVICES = (CALIBRATION_ADD_SAMPLE, CALIBRATION_COMPUTE, CALIBRATION_SAVE, CALIBRATION_LOAD, CHECK_REACH,
            LWR_CLAIM_ARM, REGISTRATION_TOUCH, REGISTRATION_COMPUTE)


def action_status_topic(action: str) -> str:
    """The hidden status topic an action server publishes its goals' states on."""
    return f"{action}/_action/status"


# -------------------------------------------------------------------------------- nodes

NODES = ("tracker_sim", "lwr_sim", "calibration", "targeting", "registration", "recorder", "robot_bridge",
         "igtl_tracker", "igtl_server")
"""Node names (one process each); the executable has the node's name."""
NODE_PACKAGES = {"tracker_sim": "tracker_sim", "lwr_sim": "lwr_sim", "calibration": "calibration",
                 "targeting": "targeting_core", "registration": "registration", "recorder": "targeting_bag",
                 "robot_bridge": "robot_bridge", "igtl_tracker": "igtl_bridge", "igtl_server": "igtl_bridge"}


def set_parameters_service(node: str) -> str:
    """The parameter service every rclpy node offers."""
    return f"/{node}/set_parameters"


# ------------------------------------------------------------------------------ QoS kinds

SENSOR_DATA = "sensor_data"
"""Best effort, volatile, keep last 5 (rclpy's ``qos_profile_sensor_data``)."""
RELIABLE = "reliable"
"""Reliable, volatile, keep last 10: rclpy's default for plain topics."""
TRANSIENT_LOCAL = "transient_local"
"""Reliable, transient local, keep last 1: latched state such as the calibration."""
ACTION_STATUS = "action_status"
"""Reliable, transient local, keep last 1 (rclpy's ``qos_profile_action_status_default``)."""

QOS_KINDS = (SENSOR_DATA, RELIABLE, TRANSIENT_LOCAL, ACTION_STATUS)


@dataclasses.dataclass(frozen=True)
class TopicSpec:
    """One topic of the graph: name, ROS 2 type (``pkg/msg/Type``) and QoS kind."""

    name: str
    msgtype: str
    qos: str


POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"

TOPICS: tuple[TopicSpec, ...] = (
    TopicSpec(TRACKER_BASE_DRF_POSE, POSE_STAMPED, SENSOR_DATA),
    TopicSpec(TRACKER_TOOL_POSE, POSE_STAMPED, SENSOR_DATA),
    TopicSpec(TRACKER_STATUS, "targeting_interfaces/msg/TrackerStatus", SENSOR_DATA),
    TopicSpec(JOINT_STATES, "sensor_msgs/msg/JointState", RELIABLE),
    TopicSpec(LWR_TCP_POSE, POSE_STAMPED, RELIABLE),
    TopicSpec(LWR_GROUND_TRUTH_TCP_POSE, POSE_STAMPED, RELIABLE),
    TopicSpec(CALIBRATION_HAND_EYE, "targeting_interfaces/msg/HandEyeCalibration", TRANSIENT_LOCAL),
    TopicSpec(TARGETING_ITERATION, "targeting_interfaces/msg/TargetingIteration", RELIABLE),
    TopicSpec(TARGETING_RESULT, "targeting_interfaces/msg/TargetingResult", RELIABLE),
    TopicSpec(TRACKER_PATIENT_DRF_POSE, POSE_STAMPED, SENSOR_DATA),
    TopicSpec(TRACKER_POINTER_POSE, POSE_STAMPED, SENSOR_DATA),
    TopicSpec(REGISTRATION_RESULT, "targeting_interfaces/msg/RegistrationResult", TRANSIENT_LOCAL),
    TopicSpec(TF, TF_MESSAGE, RELIABLE),
    TopicSpec(TF_STATIC, TF_MESSAGE, TRANSIENT_LOCAL),
    TopicSpec(ROBOT_DESCRIPTION, "std_msgs/msg/String", TRANSIENT_LOCAL),
    TopicSpec(MARKERS, "visualization_msgs/msg/MarkerArray", TRANSIENT_LOCAL),
    *(TopicSpec(action_status_topic(action), "action_msgs/msg/GoalStatusArray", ACTION_STATUS)
      for action in ACTIONS),
)
"""Every topic of the graph, as published; the recorder records these by default."""
TOPICS_BY_NAME = {spec.name: spec for spec in TOPICS}

# ---------------------------------------------------------------------- targeting results


class Status(enum.IntEnum):
    """Terminal statuses of a targeting goal; values equal the IterativeTargeting.Result
    constants (a test checks them)."""

    CONVERGED = 0
    MAX_ITERATIONS = 1
    DIVERGED = 2
    TOOL_NOT_VISIBLE = 3
    ROBOT_FAILED = 4
    INVALID_GOAL = 5
    NO_CALIBRATION = 6
    CANCELED = 7
    REFERENCE_MOVED = 8
    UNCONFIRMED = 9
    """The tracker's stated noise leaves the tolerance unconfirmable at the goal's confidence
    however many frames are taken: the goal ended early, with the bounds it reached."""


class Law(enum.IntEnum):
    """The correction law of a goal, one representation from the goal's ``law`` field to the
    recorded outcome; values equal the IterativeTargeting.Goal ``LAW_`` constants (a test
    checks them). Text (command-line options, the ``default_law`` parameter, the sweep's
    ``law=``) meets it only through :attr:`label` and :meth:`from_label`."""

    DEFAULT = 0
    """The /targeting parameter ``default_law``."""
    PAPER = 1
    ADAPTIVE = 2

    @property
    def label(self) -> str:
        """The law's name in text: ``"default"``, ``"paper"``, ``"adaptive"``."""
        return self.name.lower()

    @classmethod
    def from_label(cls, label: str, allow_default: bool = True) -> Law:
        """The law a text names; ValueError naming the choices for anything else."""
        choices = [law for law in cls if allow_default or law != cls.DEFAULT]
        for law in choices:
            if label == law.label:
                return law
        raise ValueError(f"law {label!r} is none of {', '.join(repr(law.label) for law in choices)}")

    @classmethod
    def from_code(cls, code: int) -> Law:
        """The law of a message's ``law`` field; ValueError naming the constants for anything else."""
        try:
            return cls(int(code))
        except ValueError:
            raise ValueError(f"law {code} is none of "
                             f"{', '.join(f'LAW_{law.name}={law.value}' for law in cls)}") from None


LAW_LABELS = tuple(law.label for law in Law if law != Law.DEFAULT)
"""The laws a goal can run, by name ("paper", "adaptive")."""


def status_name(code: int) -> str:
    """The name of a status code, or the number where it is none of :class:`Status`."""
    try:
        return Status(code).name
    except ValueError:
        return str(code)


class DrfVisibility(enum.IntEnum):
    """Per-DRF tracker status; values equal the ``targeting_interfaces/msg/DrfStatus``
    constants (a test checks them)."""

    OK = 0
    PARTIALLY_VISIBLE = 1
    NOT_VISIBLE = 2
    OUT_OF_VOLUME = 3
    NO_GROUND_TRUTH = 4


# ------------------------------------------------------------------------------ defaults
# The paper's figures (docs/design.md §"Defaults"); a goal field of 0 means these.

TOLERANCE_MM = 0.8
TOLERANCE_DEG = 0.05
DEPTH_TOLERANCE_MM = 2.0
"""AlignTrajectory: the tip along the guide axis from its planned place [mm] (entry and target
distances from the axis default to TOLERANCE_MM, the angle to TOLERANCE_DEG)."""
GOAL_FRAMES = (LOCALIZER, BASE_DRF, PATIENT_DRF)
"""Frames a goal's target may be expressed in."""
MAX_ITERATIONS = 100
GAIN = 1.0
CONFIDENCE = 0.95
"""Confidence of the CONVERGED claim: both true errors within tolerance."""
CONFIDENCE_RANGE = (0.5, 0.9999)
"""A goal's or parameter's confidence lies in this half-open range (lower end excluded)."""


def confidence_problem(confidence: float) -> str:
    """Why a confidence is outside :data:`CONFIDENCE_RANGE` (or NaN), or '' when it is valid."""
    low, high = CONFIDENCE_RANGE
    return "" if math.isfinite(confidence) and low < confidence <= high else \
        f"confidence must be in ({low}, {high}], got {confidence}"


def resolve_confidence(value: float, default: float = CONFIDENCE) -> float:
    """A goal's ``confidence`` field: 0 means ``default``; ValueError outside
    :data:`CONFIDENCE_RANGE`. The one place the default is applied."""
    confidence = float(default if value == 0 else value)
    if problem := confidence_problem(confidence):
        raise ValueError(problem)
    return confidence
SETTLE_SAMPLES = 10
"""Fewest fresh tool frames in a measurement (the /targeting parameter's default)."""
MAX_SAMPLES = 320
"""Most fresh tool frames in one measurement before correcting with what there is."""
SAMPLES_LIMIT = 10000
"""Largest frame count a goal or parameter may ask for."""


__all__ = [name for name in dir() if name.isupper() or name in (
    "TopicSpec", "Status", "Law", "DrfVisibility", "status_name", "action_status_topic", "set_parameters_service",
    "resolve_confidence", "confidence_problem")]
