"""The shipped Slicer markups files and their generators.

* ``targeting_bringup/config/seeg_plan.mrk.json``: the default plan (``seeg_plan.yaml``, in
  ``patient_drf``) as Line markups in ``image`` through the scene's true ``patient_T_image``,
  rounded to 0.01 mm;
* ``registration/config/phantom_fiducials.mrk.json``: the phantom's fiducials as localised on the
  images: the scene's true image positions plus a seeded isotropic Gaussian localisation error of
  RMS 3-D magnitude :data:`FLE_MM`, the FLE stated in the file.

Both are valid against Slicer's schema and equal what the generators here make (regenerate with
``scripts/ros python ros_ws/src/targeting_bringup/test/test_shipped_markups.py``).
"""

import json
import math
import pathlib

import jsonschema
import numpy as np
import pytest

from targeting_core import contract, se3
from targeting_core import markups as mk
from targeting_core import plan as pl
from tracker_sim.scene import load_scene

SRC = pathlib.Path(__file__).resolve().parents[2]
YAML_PLAN = SRC / "targeting_bringup" / "config" / "seeg_plan.yaml"
MARKUPS_PLAN = SRC / "targeting_bringup" / "config" / "seeg_plan.mrk.json"
FIDUCIALS = SRC / "registration" / "config" / "phantom_fiducials.mrk.json"
SCHEMA = json.loads((SRC / "targeting_core" / "test" / "data" / "markups-schema-v1.0.3.json").read_text())

FLE_MM = 0.3
"""The imaging FLE of the shipped fiducials: RMS magnitude of the 3-D localisation error [mm]."""
FIDUCIAL_SEED = 1998
"""Seed of the localisation errors (numpy ``default_rng``)."""


def default_plan_lines() -> tuple[list[mk.LineMarkup], str]:
    """The default plan's lines in ``image`` (0.01 mm) and the file's description."""
    image_plan = pl.plan_in_frame(pl.load_plan(YAML_PLAN), contract.IMAGE, se3.inverse(load_scene().patient_T_image))
    lines = [mk.LineMarkup(t.name, np.round(t.line.entry * 1e3, 2), np.round(t.line.target * 1e3, 2))
             for t in image_plan.trajectories]
    return lines, ("The default SEEG plan (targeting_bringup/config/seeg_plan.yaml, in "
                                      "patient_drf) in image space through the scene's true patient_T_image, "
                                      "rounded to 0.01 mm; control point 0 is the entry, 1 the target. The "
                                      f"standoff ({pl.MARKUPS_STANDOFF_MM:g} mm) is not stored: Slicer lines have "
                                      "no field for it.")


def phantom_fiducials() -> tuple[mk.FiducialSet, str]:
    """The fiducials as localised on the images (0.01 mm) and the file's description."""
    truth = load_scene().fiducials_image_mm
    rng = np.random.default_rng(FIDUCIAL_SEED)
    localised = np.array(list(truth.values())) + rng.normal(0.0, FLE_MM / math.sqrt(3.0), (len(truth), 3))
    fiducials = mk.FiducialSet(tuple(truth), np.round(localised, 2), FLE_MM)
    return fiducials, (
        f"The phantom's fiducials {', '.join(truth)} as localised on the planning images: the true image "
        f"positions (tracker_sim/config/scene.yaml, phantom.fiducials) plus an isotropic Gaussian localisation "
        f"error of RMS 3-D magnitude {FLE_MM:g} mm ({FLE_MM:g}/sqrt(3) mm per axis; numpy default_rng seed "
        f"{FIDUCIAL_SEED}), rounded to 0.01 mm. The imaging FLE is stated in the measurement "
        f"'{mk.FLE_MEASUREMENT}'.")


@pytest.mark.parametrize("path, make", [(MARKUPS_PLAN, lambda: mk.lines_to_markups(*default_plan_lines())),
                                        (FIDUCIALS, lambda: mk.fiducials_to_markups(*phantom_fiducials()))],
                         ids=["plan", "fiducials"])
def test_shipped_file_is_valid_and_what_its_generator_makes(path, make):
    data = json.loads(path.read_text())
    assert [error.message[:120] for error in jsonschema.Draft7Validator(SCHEMA).iter_errors(data)] == []
    assert data == make()


def test_default_markups_plan_is_the_yaml_plan_through_the_true_registration():
    """Through the scene's patient_T_image, each entry and target is the YAML plan's within 0.01 mm
    and the head fitted to the entries is the phantom within 0.1 mm."""
    yaml_plan = pl.load_plan(YAML_PLAN)
    image_plan = pl.load_plan(MARKUPS_PLAN)
    assert image_plan.frame == contract.IMAGE and image_plan.names == yaml_plan.names
    in_patient = pl.plan_in_frame(image_plan, contract.PATIENT_DRF, load_scene().patient_T_image)
    for mine, theirs in zip(in_patient.trajectories, yaml_plan.trajectories, strict=True):
        assert np.linalg.norm(mine.line.entry - theirs.line.entry) * 1e3 < 0.01, mine.name
        assert np.linalg.norm(mine.line.target - theirs.line.target) * 1e3 < 0.01, mine.name
        assert mine.line.standoff_m == pytest.approx(theirs.line.standoff_m)
    assert np.linalg.norm(in_patient.head.center_m - yaml_plan.head.center_m) * 1e3 < 0.1
    assert abs(in_patient.head.radius_m - yaml_plan.head.radius_m) * 1e3 < 0.1


def test_shipped_fiducials_are_the_truth_plus_the_stated_fle():
    """Names are the scene's; the 3-D errors' RMS is the stated FLE within the spread of 8 draws:
    (RMS / FLE)² is chi-square(24) / 24, in [0.25, 2.25] for all but 5e-4 of seeds; one error
    beyond 4 x FLE has odds 2e-9."""
    fiducials = mk.load_fiducials(FIDUCIALS)
    truth = load_scene().fiducials_image_mm
    assert fiducials.names == tuple(truth) and len(fiducials) == 8 and fiducials.fle_mm == FLE_MM
    errors_mm = np.linalg.norm(fiducials.image_mm - np.array(list(truth.values())), axis=1)
    rms_mm = math.sqrt(float(np.mean(errors_mm ** 2)))
    assert 0.5 * FLE_MM <= rms_mm <= 1.5 * FLE_MM and errors_mm.max() < 4.0 * FLE_MM


if __name__ == "__main__":
    print("wrote", mk.write_lines(MARKUPS_PLAN, *default_plan_lines()))
    print("wrote", mk.write_fiducials(FIDUCIALS, *phantom_fiducials()))
