"""Motion recovery's self-diagnosis through acquire (trajectory.npz, provenance, warning)
and compile (plan.json's ``source_motion``), on world cases and on a degraded flow."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from strep.cli import app
from strep.optimize.settings import OptimizerSettings
from strep.skill import load_skill
from strep.stages.compile import _source_motion


def test_acquire_records_the_diagnosis(skills) -> None:  # type: ignore[no-untyped-def]
    skill_dir = skills("bottle_placement")
    with np.load(skill_dir / "trajectory.npz") as z:
        n = z["poses"].shape[0]
        assert z["bound_pos_m"].shape == (n,) and z["bound_rot_deg"].shape == (n,)
        assert str(z["diag_depth_model"]).split("+")[0] in ("scale", "affine", "inverse-affine")
        assert z["diag_params"].shape == z["diag_param_std"].shape
        assert 0.5 < float(z["diag_rigid_inlier_fraction"]) <= 1.0
    motion = load_skill(skill_dir).skill.provenance.motion
    assert motion is not None
    assert motion["depth_model"] == str(np.load(skill_dir / "trajectory.npz")["diag_depth_model"])
    assert motion["warnings"] == []  # a well-tracked dense flow: nothing to say
    assert motion["bound_pos_max_m"] < 0.02
    assert (
        _source_motion(load_skill(skill_dir).skill, OptimizerSettings())["source_motion_warnings"]
        == []
    )


def _degrade(source: Path) -> None:
    """Keep 30 of the object's tracks only, 3 px of pixel noise, 2 % depth noise."""
    from strep.grounding import object_frame
    from strep.motion.flow import load_flow, save_flow
    from strep.scene import load_scene
    from strep.skill.models import SourceReply

    scene = load_scene(source)
    reply = SourceReply.model_validate_json((source / "vlm/source.json").read_text())
    mask = object_frame(scene, reply.grounding.manipulated).mask
    flow = load_flow(source / "flow.npz")
    px = np.rint(flow.uv[0]).astype(int)
    ok = (
        flow.visible[0]
        & mask[np.clip(px[:, 1], 0, mask.shape[0] - 1), np.clip(px[:, 0], 0, mask.shape[1] - 1)]
    )
    keep = np.flatnonzero(ok)[:30]
    rng = np.random.default_rng(0)
    uv = flow.uv[:, keep] + rng.normal(0, 3.0, flow.uv[:, keep].shape)
    uv[0] = flow.uv[0, keep]
    z = flow.points[:, keep, 2] * (1 + rng.normal(0, 0.02, flow.points[:, keep, 2].shape))
    points = scene.camera.pixels_to_camera(uv, z)
    from dataclasses import replace

    save_flow(
        source / "flow.npz",
        replace(
            flow,
            uv=uv.astype(np.float32),
            points=points.astype(np.float32),
            visible=flow.visible[:, keep],
        ),
    )


def test_an_uncertain_motion_warns_in_acquire_and_again_in_compile(
    world_case, tmp_path: Path
) -> None:  # type: ignore[no-untyped-def]
    src = tmp_path / "source"
    shutil.copytree(world_case("bottle_placement") / "source", src)
    _degrade(src)
    result = CliRunner().invoke(app, ["acquire", str(src), "-o", str(tmp_path / "skill")])
    assert result.exit_code == 0, result.output
    assert "warning: recovered object motion may be off by up to" in result.output
    assert "tolerance" in result.output
    skill = load_skill(tmp_path / "skill").skill
    motion = skill.provenance.motion
    assert motion is not None and motion["warnings"]
    again = _source_motion(skill, OptimizerSettings())
    assert again["source_motion_warnings"] == motion["warnings"]
    assert again["source_motion"]["bound_pos_max_m"] > 0.02
