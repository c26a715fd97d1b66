"""The study's cases on the batch simulator with the adaptive law (targeting_study.perturbations
and targeting_study.study over targeting_core.sweep.simulate, law="adaptive")."""

import numpy as np

from targeting_core import sweep
from targeting_study import perturbations as pert
from targeting_study import study as st


def test_batch_table2_sweep_converges_to_170_deg_and_beyond():
    """The issue's last row in the eq. (8) batch model: every Table 2 case converges at every
    N^theta on a 10-deg grid to 180 deg and on a 1-deg grid from 170 deg (the full 0.25-deg
    grid is ``scripts/sweep --paper --law adaptive``), in at most 4 moves; the paper's law on the
    same cases stops converging before 60 deg."""
    study = pert.STUDIES["scene"]
    bases, targets = [], []
    for key in pert.PERTURBATIONS:
        b0, tg = study.poses(key, pert.grid_values(key))
        bases.append(b0)
        targets.append(tg)
    base_T_tcp0, loc_T_target = np.concatenate(bases), np.concatenate(targets)
    n_theta = np.unique(np.concatenate([np.arange(0.0, 181.0, 10.0), np.arange(170.0, 181.0, 1.0)]))
    n_pose = pert.calibration_error(n_theta, study.n_axis)
    adaptive_its = sweep.simulate(base_T_tcp0[None], loc_T_target[None], n_pose[:, None], law="adaptive")
    assert st.contiguous_max(n_theta, adaptive_its >= 0) == 180.0
    assert adaptive_its.max() <= 4
    paper_its = sweep.simulate(base_T_tcp0[None], loc_T_target[None], n_pose[:, None], law="paper")
    assert st.contiguous_max(n_theta, paper_its >= 0) == 50.0


def test_batch_adaptive_with_the_study_noise_converges_at_150_deg():
    """With the study's tracker noise every T^theta case still converges at 150 deg."""
    study = pert.STUDIES["scene"]
    b0, tg = study.poses("T_theta", pert.grid_values("T_theta", 10.0))
    n_pose = pert.calibration_error(np.array([150.0]), study.n_axis)
    out = sweep.simulate(b0[None], tg[None], n_pose[:, None], law="adaptive", noise_mm=0.02, noise_deg=0.024,
                         seed=3, return_details=True)
    assert np.all(out.iterations >= 0) and np.all(np.isfinite(out.translation_error_mm))
