"""The RegistrationResult message of a computed registration, which the /registration node
publishes on /registration/result and returns from /registration/compute."""

from __future__ import annotations

import numpy as np

from registration.touching import Registration
from targeting_core import contract
from targeting_core.ros_conversions import matrix_to_pose_msg
from targeting_interfaces.msg import RegistrationResult


def patient_T_image_m(registration: Registration) -> np.ndarray:
    """The registration's ``patient_T_image`` with its translation in metres, as every pose on the graph."""
    pose = np.array(registration.patient_T_image, dtype=float)
    pose[:3, 3] *= 1e-3
    return pose


def result_msg(registration: Registration, stamp) -> RegistrationResult:
    """RegistrationResult of ``registration``, stamped ``stamp`` (when it was computed)."""
    msg = RegistrationResult()
    msg.header.stamp = stamp
    msg.header.frame_id = contract.PATIENT_DRF
    msg.child_frame_id = contract.IMAGE
    msg.patient_t_image = matrix_to_pose_msg(patient_T_image_m(registration))
    msg.fre_mm = float(registration.fre_mm)
    msg.fiducial_names = list(registration.names)
    msg.residuals_mm = [float(v) for v in registration.residuals_mm]
    msg.image_fiducials_mm = [float(v) for v in np.ravel(registration.image_mm)]
    msg.patient_fiducials_mm = [float(v) for v in np.ravel(registration.patient_mm)]
    msg.fle_mm = float(registration.fle_mm)
    msg.fle_from_fre_mm = float(registration.fle_from_fre_mm)
    msg.outlier = registration.outlier
    msg.message = registration.message
    msg.pointer_t_tip_mm = [float(v) for v in registration.pointer_t_tip_mm]
    return msg
