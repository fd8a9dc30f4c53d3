"""An inward grasp on a bar handle standing well off its door (the microwave's: axis 4.5 cm
in front of the door face, 1.1 cm radius) seen obliquely from above: the approach must go
into the door, not into the few centimetres of handle surface the camera sees, whose
normal leans toward the camera (generalization trial #4, docs/benchmark.md)."""

from __future__ import annotations

import numpy as np
import pytest

from strep.grounding import grasp_candidates
from strep.skill.models import GraspReply

from .conftest import Body, box_mesh, cylinder_mesh, look_at, pose, render, table_body

DOOR_T, STANDOFF, RADIUS = 0.025, 0.045, 0.011


def _door_with_handle(T_door: np.ndarray):
    """One body: a door slab (its front face at local x = DOOR_T / 2, normal +x) with a
    vertical bar handle on two posts, its axis STANDOFF in front of the face."""
    slab = box_mesh(DOOR_T, 0.38, 0.26)
    handle = cylinder_mesh(RADIUS, 0.17)  # axis along local z
    hx = DOOR_T / 2 + STANDOFF
    handle.translate((hx, 0.14, 0.0))
    posts = []
    for z in (0.07, -0.07):
        post = box_mesh(STANDOFF, 0.012, 0.012)
        post.translate((DOOR_T / 2 + STANDOFF / 2, 0.14, z))
        posts.append(post)
    mesh = slab + handle + posts[0] + posts[1]
    return Body("door", mesh, T_door, seed=31, cell=0.02), hx


@pytest.fixture(scope="module")
def handle_scene(tmp_path_factory):
    # the door faces -y (yaw -90 deg); the camera 35 deg off its normal in azimuth and 58 deg
    # above the table: the handle is seen from above and from the side
    T_door = pose((0.55, 0.20, 0.15), (0.0, 0.0, -90.0))
    door, hx = _door_with_handle(T_door)
    aim = T_door[:3, 3]
    az, el, dist = np.radians(-90.0 + 35.0), np.radians(58.0), 1.1
    eye = aim + dist * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    root = tmp_path_factory.mktemp("handle_scene")
    r = render([table_body(), door], look_at(tuple(eye), tuple(aim)), root / "scene", seed=7)
    return r, T_door, hx


@pytest.mark.xfail(
    strict=True,
    reason="the growing face search (5, 8, 12 cm) that passed this was reverted: it made "
    "Table I's microwave fail (demos 0 and 1, strep and NovaFlow-style: the handle leaves "
    "its circle by 23 mm, 10/10 -> 6/10; docs/grounding.md). A handle standing off its "
    "door still gets the approach of its own visible surface.",
)
def test_inward_grasp_on_a_standing_off_handle_goes_into_the_door(handle_scene) -> None:
    r, T_door, hx = handle_scene
    R = T_door[:3, :3]
    outward = R[:, 0]  # the door's normal, toward the room
    centre = T_door[:3, 3] + R @ [hx, 0.14, 0.0]  # on the handle's axis
    anchor = centre + RADIUS * outward  # the handle's front, where a VLM points
    pix = [r.pixel_of(centre + RADIUS * outward + s * 0.02 * R[:, 1]) for s in (-1, 1)]
    reply = GraspReply.model_validate(
        {
            "proposals": [
                {
                    "anchor": r.pixel_of(anchor),
                    "pointing": "inward",
                    "opening": {"cue": "pixels", "pixels": pix},
                }
            ]
        }
    )
    cand = grasp_candidates(r.scene, reply, r.mask("door"))[0]
    assert cand.feasible and cand.T_world_tcp is not None
    z = cand.T_world_tcp[:3, 2]
    off = float(np.degrees(np.arccos(np.clip(z @ -outward, -1.0, 1.0))))
    # the handle's own visible surface gave ~20 deg here (its normal leans to the camera)
    assert off < 3.0, off
    # the jaws close across the vertical handle: the opening is horizontal, along the door
    y = cand.T_world_tcp[:3, 1]
    assert abs(float(y @ R[:, 1])) > np.cos(np.radians(8.0))
    # the grasp centre is on the handle (its axis), not slid down it or into the door
    d = cand.T_world_tcp[:3, 3] - centre
    assert np.linalg.norm(d - R[:, 2] * float(d @ R[:, 2])) < 0.008
    assert cand.uncertainty is not None and cand.uncertainty.approach_sigma_deg < 3.0


def test_the_door_face_itself_is_not_a_protrusion(handle_scene) -> None:
    """An inward anchor on the flat door (no face behind it) keeps its own normal."""
    r, T_door, _ = handle_scene
    R = T_door[:3, :3]
    anchor = T_door[:3, 3] + R @ [DOOR_T / 2, -0.10, 0.0]
    reply = GraspReply.model_validate(
        {
            "proposals": [
                {"anchor": r.pixel_of(anchor), "pointing": "inward", "opening": {"cue": "normal"}}
            ]
        }
    )
    cand = grasp_candidates(r.scene, reply, r.mask("door"))[0]
    assert cand.normal is not None
    assert float(cand.normal @ R[:, 0]) > np.cos(np.radians(5.0))
