"""Stage behaviour through the real command line and a live (local HTTP) VLM.

Overwrite protection, atomicity on failure, exit codes without tracebacks, record and
replay of live replies, and the instruction precedence (-i over instruction.txt).
"""

from __future__ import annotations

import base64
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from strep.skill import load_binding, load_skill
from strep.stages.acquire import acquire
from strep.stages.adapt import adapt
from strep.vlm.errors import ReplyInvalid
from strep.vlm.session import VLMOptions

TASK = "bottle_placement"


def strep(*args: str) -> subprocess.CompletedProcess[str]:
    """``strep ARGS`` in a real subprocess (exit code and stderr as a user sees them)."""
    code = "import sys; from strep.cli import main; sys.argv = ['strep', *sys.argv[1:]]; main()"
    return subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=300
    )


def strep_here(capsys, monkeypatch, *args: str) -> subprocess.CompletedProcess[str]:
    """``strep ARGS`` through the same entry point (``strep.cli.main``), in this process."""
    from strep.cli import main

    monkeypatch.setattr(sys, "argv", ["strep", *args])
    capsys.readouterr()
    try:
        main()
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    out = capsys.readouterr()
    return subprocess.CompletedProcess(list(args), code, out.out, out.err)


def _scene_copy(case: Path, name: str, tmp_path: Path) -> Path:
    dest = tmp_path / name
    shutil.copytree(case / name, dest)
    return dest


def test_cli_acquire_overwrite_and_atomic_failure(world_case, tmp_path, capsys, monkeypatch):
    src = _scene_copy(world_case(TASK), "source", tmp_path)
    out = tmp_path / "skills" / "bottle"
    first = strep_here(capsys, monkeypatch, "acquire", str(src), "-o", str(out))
    assert first.returncode == 0, first.stderr
    assert "geometry:" in first.stdout and "point_normal" in first.stdout
    good = (out / "skill.yaml").read_bytes()

    again = strep_here(capsys, monkeypatch, "acquire", str(src), "-o", str(out))
    assert again.returncode == 2
    assert "already exists; pass --force" in again.stderr

    reply = json.loads((src / "vlm" / "source.json").read_text())
    reply["geometry"] = "cylinder"
    reply["grounding"]["manipulated"]["point"] = [5000, 10]
    (src / "vlm" / "source.json").write_text(json.dumps(reply, indent=2))
    broken = strep("acquire", str(src), "-o", str(out), "--force")
    assert broken.returncode == 2
    assert "Traceback" not in broken.stderr
    assert "vlm/source.json: invalid source reply" in broken.stderr
    assert "geometry:" in broken.stderr and "(line " in broken.stderr
    assert "grounding.manipulated.point: pixel [5000, 10] is outside the 640x480 image" in (
        broken.stderr
    )
    assert (out / "skill.yaml").read_bytes() == good  # the old skill survives
    assert sorted(p.name for p in out.parent.iterdir()) == ["bottle"]  # no temp dirs left

    (src / "vlm" / "source.json").unlink()
    missing = strep_here(capsys, monkeypatch, "acquire", str(src), "-o", str(tmp_path / "other"))
    assert missing.returncode == 2
    assert "vlm/source.json: no recorded source reply" in missing.stderr
    assert not (tmp_path / "other").exists()


def test_live_acquire_retries_records_and_replays(world_case, vlm_server, vlm, tmp_path) -> None:
    src = _scene_copy(world_case(TASK), "source", tmp_path)
    oracle = json.loads((src / "vlm" / "source.json").read_text())
    (src / "vlm" / "source.json").unlink()
    bad = json.loads(json.dumps(oracle))
    bad["phases"][-1]["frames"][1] = 10_000
    vlm_server.script = [vlm.chat(bad), vlm.chat(oracle)]
    options = VLMOptions(
        backend="live", record=True, base_url=vlm_server.base_url, model="test-vlm", retries=2
    )
    result = acquire(src, tmp_path / "live", vlm=options, keyframes=5)
    assert result.attempts == 2
    assert result.skill.provenance.vlm == "test-vlm"
    first, second = vlm_server.requests
    parts = first["messages"][0]["content"]
    listed = re.search(r"\(frames: ([0-9, ]+)\)", parts[0]["text"].replace("\n  ", " "))
    assert listed is not None
    frames = [int(i) for i in listed.group(1).split(",")]
    assert len(frames) == 4 and 0 not in frames  # 5 spread keyframes, frame 0 is image 1
    assert [p["type"] for p in parts] == ["text"] + ["image_url"] * 5  # rgb + 4 keyframes
    png = base64.b64decode(parts[1]["image_url"]["url"].split(",", 1)[1])
    assert png == (src / "rgb.png").read_bytes()
    assert "beyond the video's last frame" in second["messages"][-1]["content"]
    assert json.loads((src / "vlm" / "source.json").read_text()) == oracle  # recorded

    replay = acquire(src, tmp_path / "replay")  # recorded backend, from the saved reply
    a, b = result.skill, replay.skill
    assert b.provenance.vlm == "recorded"
    assert (a.phases, a.geometry, a.objects, a.source.target) == (
        b.phases,
        b.geometry,
        b.objects,
        b.source.target,
    )
    assert len(vlm_server.requests) == 2


def test_cli_live_flags_and_contact_sheet(
    world_case, vlm_server, vlm, tmp_path, capsys, monkeypatch
) -> None:
    src = _scene_copy(world_case(TASK), "source", tmp_path)
    vlm_server.script = [vlm.chat(json.loads((src / "vlm" / "source.json").read_text()))]
    monkeypatch.setenv("STREP_VLM_API_KEY", "sk-from-env")
    args = ["acquire", str(src), "-o", str(tmp_path / "sheet"), "--vlm", "live"]
    args += ["--vlm-url", vlm_server.base_url, "--vlm-model", "flag-model", "--contact-sheet"]
    run = strep_here(capsys, monkeypatch, *args)
    assert run.returncode == 0, run.stderr
    assert "flag-model" in run.stdout
    (request,) = vlm_server.requests
    assert request["model"] == "flag-model"
    assert vlm_server.headers[0]["Authorization"] == "Bearer sk-from-env"
    parts = request["messages"][0]["content"]
    assert [p["type"] for p in parts] == ["text", "image_url", "image_url"]
    assert "Image 2 is a contact sheet" in parts[0]["text"]


def test_force_never_replaces_a_folder_that_is_not_a_skill(world_case, tmp_path) -> None:
    from strep.errors import StrepInputError

    src = _scene_copy(world_case(TASK), "source", tmp_path)
    precious = tmp_path / "documents"
    precious.mkdir()
    (precious / "thesis.tex").write_text("keep me")
    with pytest.raises(StrepInputError, match="not a skill directory"):
        acquire(src, precious, force=True)
    assert (precious / "thesis.tex").read_text() == "keep me"
    with pytest.raises(StrepInputError, match="cannot be inside the source scene"):
        acquire(src, src / "skill")


def test_record_needs_live(world_case, tmp_path) -> None:
    src = _scene_copy(world_case(TASK), "source", tmp_path)
    with pytest.raises(Exception, match="--record saves live replies"):
        acquire(src, tmp_path / "x", vlm=VLMOptions(record=True))


def test_adapt_instruction_flag_and_incompatible_reply(world_case, skills, tmp_path) -> None:
    case = world_case(TASK)
    skill_dir = skills(TASK)
    deploy = _scene_copy(case, "deploy", tmp_path)
    text = "Put the bottle on the plate, standing up."
    binding = adapt(skill_dir, deploy, instruction=text).binding
    assert binding.instruction == text
    assert load_binding(deploy / "deployment.yaml").instruction == text
    good = (deploy / "deployment.yaml").read_bytes()

    reply = json.loads((deploy / "vlm" / "deploy.json").read_text())
    reply["geometry"] = "plane"
    reply["phases"] = list(reversed(reply["phases"]))
    (deploy / "vlm" / "deploy.json").write_text(json.dumps(reply))
    with pytest.raises(ReplyInvalid) as info:
        adapt(skill_dir, deploy)
    msg = str(info.value)
    assert "must stay the skill's 'point_normal', got 'plane'" in msg
    assert "in order by name" in msg
    assert (deploy / "deployment.yaml").read_bytes() == good  # untouched
    assert load_skill(skill_dir).skill.geometry == "point_normal"


def test_live_adapt_fixes_an_incompatible_reply_and_records(
    world_case, skills, vlm_server, vlm, tmp_path
) -> None:
    deploy = _scene_copy(world_case(TASK), "deploy", tmp_path)
    good_d = json.loads((deploy / "vlm" / "deploy.json").read_text())
    good_g = json.loads((deploy / "vlm" / "grasps.json").read_text())
    shutil.rmtree(deploy / "vlm")
    bad_d = json.loads(json.dumps(good_d))
    bad_d["geometry"] = "point"
    vlm_server.script = [vlm.chat(bad_d), vlm.chat(good_d), vlm.chat(good_g)]
    options = VLMOptions(
        backend="live", record=True, base_url=vlm_server.base_url, model="test-vlm"
    )
    result = adapt(skills(TASK), deploy, vlm=options)
    assert result.attempts == {"deploy": 2, "grasps": 1}
    assert result.binding.provenance.vlm == "test-vlm"
    assert (
        "must stay the skill's 'point_normal'"
        in (vlm_server.requests[1]["messages"][-1]["content"])
    )
    grasp_prompt = vlm_server.requests[2]["messages"][0]["content"][0]["text"]
    assert f"`{good_d['grounding']['manipulated']['label']}`" in grasp_prompt
    assert json.loads((deploy / "vlm" / "deploy.json").read_text()) == good_d
    assert json.loads((deploy / "vlm" / "grasps.json").read_text()) == good_g
