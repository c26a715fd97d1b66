"""The agreement check's judgement without the graph: a 50-frame mean is held to the scatter
the tracker's status states, so a drifting tracker still agrees with the truth."""

import dataclasses

import numpy as np
import pytest

from targeting_core.measurement import FrameNoise
from tracker_sim.check import AVERAGE_FRAMES, _predicted_rms, mean_sd_factor, summarise
from tracker_sim.optotrak import Optotrak, TrackerStream
from tracker_sim.scene import load_scene
from tracker_sim.tracker_sim_node import make_status


def test_mean_scatter_follows_the_stated_noise():
    scene = load_scene()
    assert mean_sd_factor(None) == pytest.approx(1.0 / np.sqrt(AVERAGE_FRAMES))
    assert mean_sd_factor(make_status(100.0, scene.tracker)) == pytest.approx(1.0 / np.sqrt(AVERAGE_FRAMES))
    drifting = dataclasses.replace(scene.tracker, noise_correlation_time_s=0.5, noise_correlated_fraction=0.5)
    factor = mean_sd_factor(make_status(100.0, drifting))
    assert factor == pytest.approx(np.sqrt(FrameNoise(np.eye(6), 0.01, 0.5, 0.5).variance_factor(AVERAGE_FRAMES)))
    assert factor > 4.0 / np.sqrt(AVERAGE_FRAMES)  # half the variance drifting: 50 frames help far less

    # 500 frames of a still tool from the drifting tracker agree with the truth under that factor.
    stream = TrackerStream(Optotrak(scene.bodies, drifting, seed=1))
    truth = scene.true_body_poses(scene.ready_base_T_tcp)
    measured = np.array([stream.next_frame(i * 0.01, truth)["tool"].loc_T_body for i in range(500)])
    expected = np.repeat(truth[1][None], len(measured), axis=0)
    lines, ok = summarise("tool", expected, measured, _predicted_rms(scene.tool, truth[1], drifting), factor)
    assert ok, "\n".join(lines)
    # A biased tracker (0.5 mm off) does not.
    biased = measured.copy()
    biased[:, 0, 3] += 0.5e-3
    assert not summarise("tool", expected, biased, _predicted_rms(scene.tool, truth[1], drifting), factor)[1]


def test_the_pointer_and_patient_drf_are_judged_against_the_hand_and_the_scene():
    """The check's truth for the pointer is the hand's pose at each stamp (tremor included), for
    the patient DRF the scene's; poses of another hand's motion disagree."""
    from tracker_sim.check import _compare, _Streams
    from tracker_sim.hand import Hand, HandSettings

    scene = load_scene()
    hand = Hand(scene, HandSettings("touch", "F3", 0.3), seed=2)
    stream = TrackerStream(Optotrak(scene.tracked_bodies, scene.tracker, seed=6))
    streams = _Streams(hand=hand)
    for i in range(300):
        t = 100.0 + i * 0.01
        frame = stream.next_frame(t, scene.true_tracked_poses(scene.ready_base_T_tcp, hand.patient_T_pointer(t)))
        for name in ("patient_drf", "pointer"):
            streams.received[name].append((t, t + 0.001, "localizer", frame[name].loc_T_body))
    for name in ("patient_drf", "pointer"):
        lines, ok = _compare(name, scene, streams, 300)
        assert ok and lines[0] == f"{name}: 300 frames compared", "\n".join(lines)
    streams.hand = Hand(scene, HandSettings("touch", "F3", 0.3), seed=3)  # another tremor
    assert not _compare("pointer", scene, streams, 300)[1]
