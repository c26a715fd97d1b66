"""What /igtl_server sends for each tool frame (ROS-free): the tool, the guide tip in ``image``
while a registration is in force, and the running goal's target, all as OpenIGTLink names.

``image_T_tip = (patient_T_image)⁻¹ · (loc_T_patient)⁻¹ · loc_T_tool · tool_T_tip``, with the
patient DRF's pose of the same tracker frame (equal stamps) or one at most ``pairing_s`` older.
"""

from __future__ import annotations

import numpy as np

from targeting_core import contract, se3


class LiveState:
    """The latest registration, patient DRF pose and target; :meth:`transforms` per tool frame."""

    def __init__(self, tool_T_tip: np.ndarray, pairing_s: float = 0.05) -> None:
        self.tool_T_tip = np.asarray(tool_T_tip, dtype=float)
        self.pairing_s = pairing_s
        self.patient_T_image: np.ndarray | None = None
        self._patient: tuple[float, np.ndarray] | None = None
        self.loc_T_target: np.ndarray | None = None

    def set_registration(self, patient_T_image: np.ndarray | None) -> None:
        self.patient_T_image = patient_T_image

    def set_patient(self, stamp_s: float, loc_T_patient: np.ndarray) -> None:
        self._patient = (stamp_s, loc_T_patient)

    def set_target(self, loc_T_target: np.ndarray | None) -> None:
        """The running goal's target in ``localizer``; None once the goal ended."""
        self.loc_T_target = loc_T_target

    def image_T_tip(self, stamp_s: float, loc_T_tool: np.ndarray) -> np.ndarray | None:
        """The guide tip in ``image`` at a tool frame, or None (no registration, no recent patient pose)."""
        if self.patient_T_image is None or self._patient is None:
            return None
        patient_stamp_s, loc_T_patient = self._patient
        if not 0.0 <= stamp_s - patient_stamp_s <= self.pairing_s:
            return None
        return se3.inverse(self.patient_T_image) @ se3.inverse(loc_T_patient) @ loc_T_tool @ self.tool_T_tip

    def transforms(self, stamp_s: float, loc_T_tool: np.ndarray) -> list[tuple[str, np.ndarray]]:
        """``(device name, pose [m])`` to send for one tool frame."""
        out = [(contract.IGTL_TRANSFORM_NAMES[contract.TOOL], loc_T_tool)]
        image_T_tip = self.image_T_tip(stamp_s, loc_T_tool)
        if image_T_tip is not None:
            out.append((contract.IGTL_GUIDE_TIP_TO_IMAGE, image_T_tip))
        if self.loc_T_target is not None:
            out.append((contract.IGTL_TARGET_TO_TRACKER, self.loc_T_target))
        return out
