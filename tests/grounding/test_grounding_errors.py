"""Bad cues give a GroundingError (StrepInputError, exit 2) that names the cue."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from strep.errors import StrepInputError
from strep.grounding import (
    GroundingError,
    get_matcher,
    get_segmenter,
    ground_target,
    lift_pixel,
    object_frame,
    segment_object,
)
from strep.grounding.register import register_masks
from strep.scene import Scene
from strep.skill.models import AxisCue, ManipulatedCue, TargetCue


def test_is_an_input_error() -> None:
    assert issubclass(GroundingError, StrepInputError)
    assert GroundingError("target.point", "x").cue == "target.point"


@pytest.mark.parametrize("uv", [[640, 10], [-1, 10], [10, 480], [10, -3]])
def test_pixel_off_the_image(tabletop, uv) -> None:
    with pytest.raises(GroundingError, match=r"target\.point: pixel .* off the 640x480 image"):
        lift_pixel(tabletop["source"].scene, uv, cue="target.point")


def test_no_depth_near_the_cue(tabletop) -> None:
    r = tabletop["source"]
    depth = r.scene.depth.copy()
    depth[100:140, 300:340] = 0.0
    holed = Scene(r.scene.path, r.scene.rgb, depth, r.scene.camera, None)
    with pytest.raises(
        GroundingError, match=r"target\.point \('plate'\): no depth reading within 4 px"
    ):
        ground_target(
            holed,
            "point",
            TargetCue(label="plate", box=[290, 90, 350, 150], point=[320, 120]),
        )
    # the robust lookup bridges a hole smaller than its radius
    assert lift_pixel(holed, [303, 120], cue="x", radius_px=4) is not None
    cue = TargetCue(
        label="plate", box=[250, 90, 350, 200], surface=[[260, 180], [280, 190], [320, 120]]
    )
    with pytest.raises(GroundingError, match=r"target\.surface\[2\] \('plate'\): no depth"):
        ground_target(holed, "plane", cue)


def test_pixels_in_the_black_sky_have_no_depth(tabletop) -> None:
    with pytest.raises(GroundingError, match="no depth reading"):
        lift_pixel(tabletop["source"].scene, [320, 10], cue="target.point")


@pytest.mark.parametrize(
    ("box", "what"),
    [
        ([300, 200, 250, 260], "inverted"),
        ([300, 200, 300, 200], "empty"),
        ([700, 500, 800, 600], "does not overlap"),
    ],
)
def test_bad_boxes(tabletop, box, what) -> None:
    cue = ManipulatedCue(label="bottle", point=[300, 220], box=box)
    with pytest.raises(GroundingError, match=rf"manipulated\.box \('bottle'\): .*{what}"):
        object_frame(tabletop["source"].scene, cue)


def test_box_with_nothing_above_the_table(tabletop) -> None:
    r = tabletop["source"]
    with pytest.raises(GroundingError, match=r"box: .*(nothing above the table|fewer than 20)"):
        segment_object(r.scene, [40, 400, 100, 460])


@pytest.mark.parametrize(
    ("surface", "what"),
    [
        ([[100, 300], [110, 300], [120, 300], [130, 300]], "collinear"),
        ([[100, 300], [100, 300], [120, 310]], "3 distinct"),
        ([[100, 300], [100, 300], [100, 300]], "3 distinct"),
    ],
)
def test_degenerate_surface_pixels(tabletop, surface, what) -> None:
    cue = TargetCue(label="table", box=[90, 290, 140, 320], surface=surface)
    with pytest.raises(GroundingError, match=rf"target\.surface \('table'\): .*{what}"):
        ground_target(tabletop["source"].scene, "point_normal", cue)


def test_fewer_than_three_surface_pixels(tabletop) -> None:
    cue = TargetCue.model_construct(
        label="table", box=[90, 290, 140, 320], surface=[[100, 300], [110, 305]]
    )
    with pytest.raises(GroundingError, match="at least 3 surface pixels, got 2"):
        ground_target(tabletop["source"].scene, "plane", cue)


def test_missing_cues_for_the_geometry(tabletop) -> None:
    s = tabletop["source"].scene
    cue = TargetCue(label="plate", box=[90, 290, 140, 320])
    with pytest.raises(GroundingError, match=r"target\.point \('plate'\): missing"):
        ground_target(s, "point", cue)
    with pytest.raises(GroundingError, match=r"target\.surface \('plate'\)"):
        ground_target(s, "point_normal", cue)
    with pytest.raises(GroundingError, match=r"target\.axis \('plate'\): missing"):
        ground_target(s, "axis", cue)


def test_axis_pixels_too_close(tabletop) -> None:
    cue = TargetCue(
        label="door",
        box=[90, 290, 140, 320],
        axis=AxisCue(along=[[100, 300], [101, 300]], origin=[100, 300]),
    )
    with pytest.raises(GroundingError, match=r"target\.axis\.along \('door'\): .*less than 1 cm"):
        ground_target(tabletop["source"].scene, "axis", cue)


def test_registration_without_texture_fails_naming_the_object(tabletop) -> None:
    src, dep = tabletop["source"], tabletop["deploy"]
    flat = Scene(
        src.scene.path, np.full_like(src.scene.rgb, 128), src.scene.depth, src.scene.camera, None
    )
    ms, md = src.mask("box"), dep.mask("box")
    with pytest.raises(GroundingError, match=r"registration of 'box': too few correspondences"):
        register_masks(flat, ms, dep.scene, md, label="box", fallback=False)
    # by default the shape fallback takes over (and says so)
    reg = register_masks(flat, ms, dep.scene, md, label="box")
    assert reg.method == "geometric"


def test_registration_of_different_objects_fails_naming_the_object(tabletop) -> None:
    src, dep = tabletop["source"], tabletop["deploy"]

    def scrambled(rgb0, mask0, rgb1, mask1):
        """Matches from an unrelated region: no rigid motion explains them."""
        rng = np.random.default_rng(0)
        v0, u0 = np.nonzero(mask0)
        v1, u1 = np.nonzero(mask1)
        i, j = rng.choice(len(v0), 40), rng.choice(len(v1), 40)
        return np.c_[u0[i], v0[i]].astype(float), np.c_[u1[j], v1[j]].astype(float)

    with pytest.raises(GroundingError, match=r"registration of 'box': too few rigid inliers"):
        register_masks(
            src.scene,
            src.mask("box"),
            dep.scene,
            dep.mask("cabinet"),
            label="box",
            matcher=scrambled,
            fallback=False,
        )
    with pytest.raises(
        GroundingError, match=r"registration of 'box': too few rigid inliers.*shape"
    ):
        register_masks(
            src.scene,
            src.mask("box"),
            dep.scene,
            dep.mask("cabinet"),
            label="box",
            matcher=scrambled,
        )


@pytest.mark.skipif(
    importlib.util.find_spec("sam2") is not None or importlib.util.find_spec("kornia") is not None,
    reason="the optional backends are installed here",
)
def test_unknown_and_absent_backends() -> None:
    with pytest.raises(GroundingError, match=r"unknown backend 'sam2'.*install"):
        get_segmenter("sam2")
    with pytest.raises(GroundingError, match=r"unknown backend 'loftr'.*kornia"):
        get_matcher("loftr")
    assert callable(get_segmenter("box_depth")) and callable(get_matcher("sift"))


def test_grasp_proposal_off_the_image_is_an_infeasible_candidate(tabletop) -> None:
    from strep.grounding import grasp_candidates
    from strep.skill.models import GraspReply

    r = tabletop["source"]
    reply = GraspReply.model_validate(
        {"proposals": [{"anchor": [700, 20], "pointing": "down", "opening": {"cue": "normal"}}]}
    )
    gs = grasp_candidates(r.scene, reply, r.mask("box"))
    assert len(gs) == 2 and not any(g.feasible for g in gs)
    assert gs[0].reason.startswith("grasps.proposals[0].anchor: pixel [700, 20] is off")
    assert gs[0].T_world_tcp is None
    with pytest.raises(GroundingError, match="object mask: shape"):
        grasp_candidates(r.scene, reply, r.mask("box")[:-1])
