"""The ten findings of issue 15 (and its "smaller" ones), each reproduced as a test.

Every test here failed on the code before the fix (checked by running this file against
the old tree): exit 3 or exit 0 where bad input must exit 2 naming the file, or a good
output lost.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from reliability_mutate import (
    corrupt_npz_member,
    edit_yaml,
    nested_json,
    png_claiming,
    rerecord_hash,
    sha256,
)
from reliability_support import Good, assert_refused, run_cli, run_sub


def _compile(g: Good, out: Path | None = None, *extra: str) -> tuple[int, str, str]:
    return run_cli(
        "compile", g.skill, g.deploy, "-o", out or g.root / "o", "-q", "--no-plots", *extra
    )


def _manifest(g: Good, settings: dict | None = None, scene: Path | None = None) -> Path:
    m = g.root / "batch.yaml"
    body = {
        "skills": [str(g.skill)],
        "scenes": [str(scene or g.deploy)],
        "settings": settings or {},
    }
    m.write_text(json.dumps(body), encoding="utf-8")  # JSON is YAML
    return m


# ------------------------------------------------------------------ 1. image bombs


def test_1_png_header_claiming_30000_squared_is_bad_input(good: Good) -> None:
    (good.deploy / "rgb.png").write_bytes(png_claiming(30000, 30000))
    assert_refused(_compile(good), good.deploy / "rgb.png")


def test_1_real_image_above_the_pixel_cap_is_refused_before_decoding(tmp_path: Path) -> None:
    from PIL import Image

    from strep.scene import Camera, SceneError, load_scene, write_scene

    cam = Camera.looking_at([1.0, 0.0, 1.0], [0.0, 0.0, 0.0], width=4100, height=4100)
    write_scene(tmp_path / "s", np.zeros((8, 8, 3), np.uint8), np.zeros((8, 8)), cam)
    Image.new("RGB", (4100, 4100)).save(tmp_path / "s" / "rgb.png")
    Image.new("I;16", (4100, 4100)).save(tmp_path / "s" / "depth.png")
    with pytest.raises(SceneError, match=r"rgb\.png: image is 4100x4100 pixels"):
        load_scene(tmp_path / "s")


# ------------------------------------------------------------------ 2. deep JSON


def test_2_source_reply_nested_100000_deep_is_bad_input(good: Good, tmp_path: Path) -> None:
    (good.source / "vlm" / "source.json").write_text(nested_json(100_000), encoding="utf-8")
    result = run_cli("acquire", good.source, "-o", tmp_path / "sk")
    assert_refused(result, good.source / "vlm" / "source.json")


def test_2_grasp_reply_nested_100000_deep_is_bad_input(good: Good) -> None:
    (good.deploy / "deployment.yaml").unlink()  # compile runs adapt, which reads grasps.json
    (good.deploy / "vlm" / "grasps.json").write_text(nested_json(100_000), encoding="utf-8")
    assert_refused(_compile(good), good.deploy / "vlm" / "grasps.json")


# ------------------------------------------------------------------ 3. npz CRC


def _crc_broken(g: Good) -> Path:
    path = g.skill / "trajectory.npz"
    old = sha256(path)
    corrupt_npz_member(path)
    rerecord_hash(g.skill, "trajectory.npz", old)
    return path


def test_3_trajectory_with_a_crc_error_fails_validate_strict_and_compile(good: Good) -> None:
    _crc_broken(good)
    assert_refused(run_cli("validate", "--strict", good.skill), "trajectory.npz", says="CRC")
    assert_refused(_compile(good), "trajectory.npz", says="CRC")


def test_3_in_a_batch_the_crc_error_is_an_invalid_job(good: Good) -> None:
    _crc_broken(good)
    rc, out, err = run_cli("batch", _manifest(good), "-o", good.root / "b", "--sequential")
    assert rc == 2, out + err
    assert ": invalid:" in err and "CRC" in err and "error:" not in err.replace("error: ", "")


# ------------------------------------------------------------------ 4. YAML tags


@pytest.mark.parametrize("tag", ["!!python/object/apply:os.system", "!foo", "!bar-on-the-root"])
def test_4_tags_on_sequences_and_mappings_are_refused(good: Good, tag: str) -> None:
    yml = good.skill / "skill.yaml"
    lines = yml.read_text(encoding="utf-8").splitlines()
    if tag.endswith("-on-the-root"):  # a tag on the top-level mapping
        lines.insert(1, tag.removesuffix("-on-the-root"))
    else:  # frames: [0, 39] -> frames: !tag [0, 39] (a valid window under the tag)
        k = next(i for i, line in enumerate(lines) if line.strip().startswith("frames: ["))
        lines[k] = lines[k].replace("frames: [", f"frames: {tag} [", 1)
    yml.write_text("\n".join(lines) + "\n", encoding="utf-8")
    assert_refused(run_cli("validate", good.skill), yml, says="tag")


# ------------------------------------------------------------------ 5./6. -o


def test_5_output_under_a_regular_file_is_bad_input(good: Good) -> None:
    (good.root / "somefile").write_text("x")
    out = good.root / "somefile" / "sub"
    assert_refused(_compile(good, out), good.root / "somefile", says="not a directory")


def _unprivileged() -> list[str]:
    """A prefix that drops root's permission override (root ignores chmod), or []."""
    if os.geteuid() != 0:
        return []
    if shutil.which("setpriv") is None:
        pytest.skip("running as root without setpriv: cannot make a directory read-only")
    return ["setpriv", "--bounding-set=-dac_override,-dac_read_search", "--"]


def test_6_read_only_output_directory_is_refused_before_the_work(good: Good) -> None:
    ro = good.root / "ro"
    ro.mkdir()
    (good.deploy / "deployment.yaml").unlink()  # adapt would write it if the work started
    os.chmod(ro, 0o555)
    try:
        result = run_sub(
            "compile", good.skill, good.deploy, "-o", ro / "out", "-q", prefix=_unprivileged()
        )
    finally:
        os.chmod(ro, 0o755)
    assert_refused(result, ro, says="cannot write")
    assert not (good.deploy / "deployment.yaml").exists(), "the work ran before the check"


# ------------------------------------------------------------------ 7. batch keeps good plans


def _make_infeasible(scene: Path) -> None:
    def edit(data: dict) -> None:
        for cand in data["grasp_candidates"]:
            cand["feasible"] = False
            cand["reason"] = "made infeasible by the test"

    edit_yaml(scene / "deployment.yaml", edit)


def test_7_batch_rerun_that_turns_infeasible_keeps_the_good_plan(good: Good) -> None:
    manifest, out = _manifest(good, {"plots": False}), good.root / "b"
    rc, o, e = run_cli("batch", manifest, "-o", out, "--sequential")
    assert rc == 0, o + e
    (job,) = [p for p in out.iterdir() if p.is_dir() and not p.name.startswith(".")]
    before = (job / "trajectory.npz").read_bytes()
    _make_infeasible(good.deploy)
    rc, o, e = run_cli("batch", manifest, "-o", out, "--sequential")
    assert rc == 1, o + e
    assert json.loads((job / "plan.json").read_text())["status"] == "ok"
    assert (job / "trajectory.npz").read_bytes() == before
    beside = job.with_name(job.name + ".infeasible")
    assert json.loads((beside / "plan.json").read_text())["status"] == "infeasible"
    assert "was kept" in e


# ------------------------------------------------------------------ 8. camera.yaml values


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("cx", float("nan")),
        ("cy", float("inf")),
        ("translation", float("nan")),
        ("fx", float("inf")),
        ("fx", 1e300),
        ("depth_scale", float("inf")),
        ("depth_scale", 1e300),
    ],
)
def test_8_non_finite_or_absurd_camera_values_name_camera_yaml(
    good: Good, field: str, value: float
) -> None:
    def edit(data: dict) -> None:
        if field == "translation":
            data["T_world_camera"][0][3] = value
        else:
            data[field] = value

    edit_yaml(good.deploy / "camera.yaml", edit)
    _rc, _out, err = result = _compile(good)
    assert_refused(result, good.deploy / "camera.yaml")
    assert "RuntimeWarning" not in err


# ------------------------------------------------------------------ 9. text as flow.npz


def test_9_text_saved_as_flow_npz_is_not_called_pickled(good: Good, tmp_path: Path) -> None:
    (good.source / "flow.npz").write_text("uv,points\n1,2\n", encoding="utf-8")
    result = run_cli("acquire", good.source, "-o", tmp_path / "sk")
    assert_refused(result, good.source / "flow.npz", says="not a zip archive")
    assert "pickle" not in (result[1] + result[2]).lower()


# ------------------------------------------------------------------ 10. batch exit codes


def _raise_internal_or_bad(job: object) -> object:
    from strep.batch.plan import PairJob
    from strep.errors import StrepInputError

    assert isinstance(job, PairJob)
    # by the scene's name: the job's text holds a content hash, where "bad" can occur
    if job.scene_dir.name == "bad_scene":
        raise StrepInputError("bad input of this job")
    raise RuntimeError("a bug in this job")


def test_10_an_internal_error_outranks_bad_input_in_the_batch_exit_code(good: Good) -> None:
    from strep.batch.runner import run_batch

    bad = good.root / "bad_scene"
    shutil.copytree(good.deploy, bad)
    manifest = good.root / "m.yaml"
    manifest.write_text(
        json.dumps({"skills": [str(good.skill)], "scenes": [str(good.deploy), str(bad)]})
    )
    report = run_batch(
        manifest, good.root / "b", executor="sequential", job_fn=_raise_internal_or_bad
    )
    assert sorted(r.status for r in report.results) == ["error", "invalid"]
    assert report.exit_code == 3


def test_10_an_invalid_job_names_the_users_scene_not_the_copy(good: Good) -> None:
    (good.deploy / "camera.yaml").write_text("width: [\n", encoding="utf-8")
    rc, out, err = run_cli("batch", _manifest(good), "-o", good.root / "b", "--sequential")
    assert rc == 2, out + err
    assert str(good.deploy / "camera.yaml") in err
    assert ".tmp-" not in err


# ------------------------------------------------------------------ smaller ones


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_stale_temporary_dirs_of_dead_compiles_are_removed(good: Good) -> None:
    stale = good.out.with_name(f".{good.out.name}.tmp-{_dead_pid()}")
    stale.mkdir()
    (stale / "plan.json").write_text("{}")
    mine = good.out.with_name(f".{good.out.name}.tmp-{os.getpid()}-live")
    mine.mkdir()  # a live writer's (this process): kept
    (good.deploy / "camera.yaml").write_text("width: [\n")  # fails fast, after the clean-up
    rc, _, _ = _compile(good, good.out, "--force")
    assert rc == 2
    assert not stale.exists() and mine.exists()
    assert json.loads((good.out / "plan.json").read_text())["status"] == "ok"


def test_symlink_escaping_the_skill_dir_fails_validate_strict(good: Good, tmp_path: Path) -> None:
    outside = tmp_path / "outside.png"
    outside.write_bytes(b"x")
    (good.skill / "source" / "extra.png").symlink_to(outside)
    assert_refused(
        run_cli("validate", "--strict", good.skill), "source/extra.png", says="outside the skill"
    )


def test_non_rigid_trajectory_rotations_are_refused(good: Good) -> None:
    path = good.skill / "trajectory.npz"
    old = sha256(path)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["poses"] = arrays["poses"].copy()
    arrays["poses"][:, :3, :3] *= 2.0
    np.savez(path, **arrays)
    rerecord_hash(good.skill, "trajectory.npz", old)
    assert_refused(run_cli("validate", "--strict", good.skill), "trajectory.npz", says="rigid")
    assert_refused(_compile(good), "trajectory.npz", says="rigid")


def test_unknown_optimizer_setting_is_bad_input_naming_the_key(good: Good) -> None:
    manifest = _manifest(good, {"optimizer": {"lambda_pp": 1}})
    rc, out, err = run_cli("batch", manifest, "-o", good.root / "b", "--sequential")
    assert rc == 2, out + err
    assert "lambda_pp" in err and "unknown optimizer setting" in err
