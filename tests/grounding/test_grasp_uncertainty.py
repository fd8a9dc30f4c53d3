"""Grasp uncertainty from the cues' pixel geometry, on the raycast table top (not the world)."""

from __future__ import annotations

import numpy as np

from strep.grounding import grasp_candidates, segment_object
from strep.grounding.grasps import CUE_NOISE_PX, ILL_POSED_SIGMA_DEG, MAX_WIDTH_M
from strep.skill.models import GraspReply


def body_point(r, name: str, local) -> np.ndarray:
    T = r.body_by_name(name).T_world_body
    return T[:3, :3] @ np.asarray(local, float) + T[:3, 3]


def _down(anchor: list[int], pixels: list[list[int]]) -> dict:
    return {"anchor": anchor, "pointing": "down", "opening": {"cue": "pixels", "pixels": pixels}}


def _setup(tabletop):
    r = tabletop["source"]
    top = body_point(r, "box", [0, 0, 0.05])
    mask = segment_object(r.scene, r.box_of("box"), point=r.pixel_of(top))
    a = np.array(r.pixel_of(top))
    b = np.array(r.pixel_of(body_point(r, "box", [0, 0.04, 0.05])))
    d = (b - a) / np.linalg.norm(b - a)  # image direction of the box's y axis
    return r, mask, a, d


def _turn_deg(y: np.ndarray, y0: np.ndarray) -> float:
    a = float(np.degrees(np.arctan2(np.cross(y0, y)[2], float(y0 @ y))))
    return (a + 90.0) % 180.0 - 90.0


def test_two_close_opening_pixels_make_an_ill_posed_grasp(tabletop) -> None:
    r, mask, a, d = _setup(tabletop)
    wide = [list(np.rint(a - 20 * d).astype(int)), list(np.rint(a + 20 * d).astype(int))]
    close = [list(np.rint(a - 2 * d).astype(int)), list(np.rint(a + 2 * d).astype(int))]
    reply = GraspReply.model_validate({"proposals": [_down(list(a), wide), _down(list(a), close)]})
    gs = grasp_candidates(r.scene, reply, mask)
    good, bad = gs[0].uncertainty, gs[2].uncertainty
    assert good is not None and bad is not None
    assert gs[0].feasible and gs[2].feasible  # grounding keeps both: selection decides
    assert good.opening_sigma_deg < 10 and not good.ill_posed
    assert bad.opening_sigma_deg > ILL_POSED_SIGMA_DEG and bad.ill_posed
    assert "4 px apart" in bad.why[0]
    assert good.approach_sigma_deg == 0.0  # down is a fixed direction
    assert gs[1].uncertainty == good  # the twin shares it
    # the jaw margin is the worst case over the opening's uncertainty
    assert good.width_m is not None and good.width_worst_m is not None
    assert good.width_worst_m >= good.width_m
    assert abs(good.jaw_margin_m - (MAX_WIDTH_M - good.width_worst_m)) < 1e-3
    assert bad.width_worst_m is None or bad.width_worst_m >= good.width_worst_m
    assert 0 < good.position_sigma_m < 0.01


def test_opening_sigma_matches_the_spread_under_pixel_noise(tabletop) -> None:
    """Monte Carlo: jitter both cue pixels by CUE_NOISE_PX (Gaussian, rounded as a VLM's
    integers are) and compare the angle spread of y_i with the predicted sigma."""
    r, mask, a, d = _setup(tabletop)
    rng = np.random.default_rng(3)
    for half in (4.0, 12.0):
        nominal = [list(np.rint(a - half * d).astype(int)), list(np.rint(a + half * d).astype(int))]
        g0 = grasp_candidates(
            r.scene, GraspReply.model_validate({"proposals": [_down(list(a), nominal)]}), mask
        )[0]
        y0 = g0.T_world_tcp[:3, 1]
        turns = []
        for _ in range(8):
            props = []
            for _ in range(3):
                px = np.array(nominal, float) + rng.normal(0, CUE_NOISE_PX, (2, 2))
                props.append(_down(list(a), np.rint(px).astype(int).tolist()))
            for g in grasp_candidates(
                r.scene, GraspReply.model_validate({"proposals": props}), mask
            )[::2]:
                if g.feasible:
                    turns.append(_turn_deg(g.T_world_tcp[:3, 1], y0))
        spread = float(np.std(turns))
        predicted = g0.uncertainty.opening_sigma_deg
        assert len(turns) >= 20
        assert 0.5 * predicted < spread < 2.0 * predicted, (half, spread, predicted)


def test_inward_grasp_carries_the_normal_fit_uncertainty(tabletop) -> None:
    r = tabletop["source"]
    T_b = r.body_by_name("bottle").T_world_body
    cam = r.scene.camera.T_wc[:3, 3]
    toward = (cam - T_b[:3, 3])[:2]
    toward = np.array([*toward / np.linalg.norm(toward), 0.0])
    across = np.cross([0, 0, 1.0], toward)
    side = T_b[:3, 3] + 0.032 * toward + [0, 0, 0.02]
    pix = [r.pixel_of(T_b[:3, 3] + s * 0.05 * across + [0, 0, 0.02]) for s in (1, -1)]
    reply = GraspReply.model_validate(
        {
            "proposals": [
                {
                    "anchor": r.pixel_of(side),
                    "pointing": "inward",
                    "opening": {"cue": "pixels", "pixels": pix},
                }
            ]
        }
    )
    mask = segment_object(r.scene, r.box_of("bottle"), point=r.pixel_of(side))
    u = grasp_candidates(r.scene, reply, mask)[0].uncertainty
    assert u is not None and not u.ill_posed
    assert 0.0 < u.approach_sigma_deg < 10.0
    # a bottle grasped from the side: the TCP can slide along its (vertical) axis
    assert u.along_m[0] < 0 < u.along_m[1]
