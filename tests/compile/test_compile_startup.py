"""A recompile's start-up and reuse: what it imports, the occupancy cache, same plans.

The bundled bottle example is acquired once; ``strep compile`` runs as a subprocess
with its own cache directory (``STREP_CACHE_DIR``). The first compile computes the
scene's occupancy and stores it; the recompile into the same output reads it back and
must neither load the scene's images nor segment (no OpenCV, PIL, scipy.ndimage, and
no jinja2 through OSQP) and must give the same plan bytes as a compile without cache.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "bottle_placement"
#: runs the CLI in-process, then reports which of these the main process imported
PROBE = (
    "import sys\n"
    "from strep.cli import main\n"
    "try:\n"
    "    main()\n"
    "except SystemExit as e:\n"
    "    code = e.code\n"
    "mods = ('cv2', 'PIL', 'scipy.ndimage', 'jinja2', 'matplotlib', 'open3d')\n"
    "print('IMPORTED=' + ','.join(m for m in mods if m in sys.modules), file=sys.stderr)\n"
    "sys.exit(code)\n"
)


@pytest.fixture(scope="module")
def skill(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from strep.stages.acquire import acquire

    out = tmp_path_factory.mktemp("startup") / "skill"
    acquire(EXAMPLE / "source", out, name="bottle_placement")
    return out


def _compile(skill: Path, scene: Path, out: Path, cache: Path | None) -> set[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("STREP_DEBUG", "STREP_CACHE")}
    env["PYTHONPATH"] = str(REPO)
    if cache is None:
        env["STREP_CACHE"] = "0"
    else:
        env["STREP_CACHE_DIR"] = str(cache)
    cmd = [sys.executable, "-c", PROBE, "compile", str(skill), str(scene), "-o", str(out)]
    proc = subprocess.run(
        [*cmd, "--json", "--no-plots", "--no-timings"],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert json.loads(proc.stdout)["status"] == "ok"
    line = [x for x in proc.stderr.splitlines() if x.startswith("IMPORTED=")][-1]
    return {m for m in line.removeprefix("IMPORTED=").split(",") if m}


def test_recompile_reads_the_cached_occupancy_and_imports_no_image_code(
    skill: Path, tmp_path: Path
) -> None:
    scene = tmp_path / "scene"
    shutil.copytree(EXAMPLE / "deploy", scene)
    cache = tmp_path / "cache"
    first = _compile(skill, scene, tmp_path / "out", cache)
    assert "cv2" in first  # a first compile segments the scene
    entries = list((cache / "occupancy").glob("*.npz"))
    assert len(entries) == 1
    first_bytes = (tmp_path / "out" / "trajectory.npz").read_bytes()

    again = _compile(skill, scene, tmp_path / "out", cache)
    assert again.isdisjoint({"cv2", "PIL", "scipy.ndimage", "jinja2", "matplotlib", "open3d"})
    assert (tmp_path / "out" / "trajectory.npz").read_bytes() == first_bytes

    # without the cache, from the same previous output: the occupancy is recomputed
    shutil.copytree(tmp_path / "out", tmp_path / "out_nocache")
    uncached = _compile(skill, scene, tmp_path / "out_nocache", None)
    assert "cv2" in uncached
    assert (tmp_path / "out_nocache" / "trajectory.npz").read_bytes() == first_bytes
    assert list((cache / "occupancy").glob("*.npz")) == entries
