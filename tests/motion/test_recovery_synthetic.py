"""Rigid motion recovery on synthetic flows with known truth (SPEC section 4, paper III.D).

The flows: a textured box or cylinder lifted, tapped at 2.5 Hz and carried; 30 % of
the mask's tracks are a non-rigid hand, 3 % gross outliers, 2 mm noise, 20 %
occlusion in bursts plus a 4-frame full occlusion, tracker depth 7 % off plus 3 cm.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from strep.errors import StrepInputError
from strep.geometry.se3 import pose_errors
from strep.motion.recovery import MotionRecovery, RecoverySettings, recover_object_motion
from strep.motion.synthetic import SyntheticFlow, make_synthetic_flow


def _recover(syn: SyntheticFlow, settings: RecoverySettings | None = None) -> MotionRecovery:
    return recover_object_motion(
        syn.flow, syn.object_mask, syn.depth_m, syn.camera, syn.T_world_obj0, settings=settings
    )


@pytest.fixture(scope="module", params=["box", "cylinder"])
def case(request: pytest.FixtureRequest) -> tuple[SyntheticFlow, MotionRecovery]:
    syn = make_synthetic_flow(shape=request.param, n_tracks=1000, seed=3)
    return syn, _recover(syn)


def test_accuracy_under_outliers_noise_occlusion_and_depth_error(case) -> None:  # type: ignore[no-untyped-def]
    syn, rec = case
    dp, dr = pose_errors(rec.T_world_obj, syn.T_world_obj_true)
    assert np.median(dp) < 0.003, f"median position error {np.median(dp) * 1e3:.2f} mm"
    assert np.degrees(np.median(dr)) < 1.5, (
        f"median rotation error {np.degrees(np.median(dr)):.2f} deg"
    )
    assert np.percentile(dp, 95) < 0.008
    np.testing.assert_array_equal(rec.T_world_obj[0], syn.T_world_obj0)
    assert rec.T_world_obj.shape == (200, 4, 4) and rec.fps == 30.0
    assert rec.n_object_tracks > 500


def test_full_occlusion_is_bridged_and_flagged(case) -> None:  # type: ignore[no-untyped-def]
    # the tracker's guesses for the occluded tracks are poor here (1 cm noise + drift)
    # the tracker's guesses for the occluded tracks are poor here (1 cm noise + drift)
    _syn, rec = case
    assert rec.bridged[120:124].all()
    assert rec.from_occluded is not None and not rec.from_occluded.any()
    assert rec.from_occluded is not None and not rec.from_occluded.any()
    assert rec.bridged.sum() == 4
    assert np.isnan(rec.residual_rms_m[120:124]).all()
    assert (rec.inlier_count[~rec.bridged] >= 8).all()
    assert np.nanmedian(rec.residual_rms_m) < 0.006


def test_depth_alignment_recovers_the_affine_depth(case) -> None:  # type: ignore[no-untyped-def]
    _syn, rec = case
    # truth: z_trk = 1.07 z + 0.03, so z = (z_trk - 0.03) / 1.07; compare at the object's depth
    for z in (0.8, 1.0, 1.2):
        z_trk = 1.07 * z + 0.03
        assert abs(rec.depth_scale * z_trk + rec.depth_shift_m - z) < 0.003


def test_fast_taps_survive_the_smoothing() -> None:
    syn = make_synthetic_flow(n_tracks=600, seed=5, full_occlusion=None)
    tap = slice(70, 140)  # inside the tapping window (frames 60..149)
    z_true = syn.T_world_obj_true[tap, 2, 3]
    ptp_true = np.ptp(z_true)
    z = _recover(syn).T_world_obj[tap, 2, 3]
    assert abs(np.ptp(z) - ptp_true) < 0.1 * ptp_true
    assert np.max(np.abs(z - z_true)) < 0.004
    # A 1 Hz low-pass would flatten them: the check above can tell.
    low = replace(RecoverySettings(), smoothing="butterworth", smoothing_cutoff_hz=1.0)
    flat = _recover(syn, low).T_world_obj[tap, 2, 3]
    assert np.ptp(flat) < 0.5 * ptp_true
    both = replace(RecoverySettings(), smoothing="butterworth")  # the 6 Hz Butterworth keeps them
    z_bw = _recover(syn, both).T_world_obj[tap, 2, 3]
    assert abs(np.ptp(z_bw) - ptp_true) < 0.1 * ptp_true


def test_smoothing_reduces_noise_of_a_poorly_tracked_object() -> None:
    syn = make_synthetic_flow(n_tracks=150, noise_m=0.004, seed=3)
    off = _recover(syn, replace(RecoverySettings(), smoothing_cutoff_hz=None))
    on = _recover(syn)
    dp_off, dr_off = pose_errors(off.T_world_obj, syn.T_world_obj_true)
    dp_on, dr_on = pose_errors(on.T_world_obj, syn.T_world_obj_true)
    assert np.median(dp_on) < 0.85 * np.median(dp_off)
    assert np.median(dr_on) < 0.8 * np.median(dr_off)


def test_per_frame_depth_drift_is_measured_on_the_background_and_removed() -> None:
    syn = make_synthetic_flow(n_tracks=800, seed=7, depth_drift=0.025, depth_jitter=0.003)
    rec = _recover(syn)
    assert rec.depth_gain is not None and syn.depth_gain_true is not None
    err = np.abs(rec.depth_gain - syn.depth_gain_true)  # median of ~100 noisy depth ratios
    assert err.max() < 3e-3 and np.median(err) < 1e-3
    dp, _ = pose_errors(rec.T_world_obj, syn.T_world_obj_true)
    assert np.median(dp) < 0.003
    # Without the correction the drift shows up as centimetres of error.
    off = _recover(syn, replace(RecoverySettings(), per_frame_depth_gain=False))
    dp_off, _ = pose_errors(off.T_world_obj, syn.T_world_obj_true)
    assert np.median(dp_off) > 3 * np.median(dp)


def test_occluded_track_predictions_fill_a_full_occlusion_when_they_agree() -> None:
    syn = make_synthetic_flow(n_tracks=800, seed=8, occluded_noise_m=0.002)
    rec = _recover(syn)
    assert rec.from_occluded is not None and rec.from_occluded[120:124].all()
    assert not rec.bridged.any()
    dp, _ = pose_errors(rec.T_world_obj[120:124], syn.T_world_obj_true[120:124])
    assert dp.max() < 0.004
    off = _recover(syn, replace(RecoverySettings(), use_occluded_tracks=False))
    assert off.bridged[120:124].all()


def test_clean_flow_is_recovered_exactly() -> None:
    syn = make_synthetic_flow(
        n_tracks=300,
        n_frames=60,
        hand_fraction=0.0,
        gross_outlier_fraction=0.0,
        noise_m=0.0,
        occlusion_fraction=0.0,
        full_occlusion=None,
        metric=True,
        seed=1,
    )
    rec = _recover(syn, replace(RecoverySettings(), smoothing_cutoff_hz=None))
    dp, dr = pose_errors(rec.T_world_obj, syn.T_world_obj_true)
    assert dp.max() < 1e-5 and dr.max() < 1e-5
    assert rec.depth_scale == 1.0 and rec.depth_shift_m == 0.0
    assert not rec.bridged.any()


def test_bad_input_is_a_clear_error() -> None:
    syn = make_synthetic_flow(n_tracks=200, n_frames=20, seed=2, full_occlusion=None)
    empty = np.zeros_like(syn.object_mask)
    with pytest.raises(StrepInputError, match="object mask selects 0 tracks"):
        recover_object_motion(syn.flow, empty, syn.depth_m, syn.camera, syn.T_world_obj0)
    with pytest.raises(StrepInputError, match="object mask has shape"):
        recover_object_motion(
            syn.flow, syn.object_mask[:-1], syn.depth_m, syn.camera, syn.T_world_obj0
        )
    with pytest.raises(StrepInputError, match="depth image has shape"):
        recover_object_motion(
            syn.flow, syn.object_mask, syn.depth_m[:, :-1], syn.camera, syn.T_world_obj0
        )
    with pytest.raises(StrepInputError, match="T_world_obj0"):
        recover_object_motion(syn.flow, syn.object_mask, syn.depth_m, syn.camera, 2 * np.eye(4))
    with pytest.raises(StrepInputError, match="measured frame-0 depth"):
        recover_object_motion(
            syn.flow, syn.object_mask, np.zeros_like(syn.depth_m), syn.camera, syn.T_world_obj0
        )
