"""The start-up trims: OSQP without jinja2, scipy without its docstring notes, grounding's
submodules imported on use. Each runs in a fresh interpreter (imports are per process)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def _run(code: str) -> str:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout.strip()


def test_osqp_imports_without_jinja2_and_still_solves_and_generates_code() -> None:
    out = _run(
        "import sys, numpy as np, scipy.sparse as sp\n"
        "from strep.optimize.qp import import_osqp\n"
        "osqp = import_osqp()\n"
        "print('jinja2' in sys.modules)\n"
        "s = osqp.OSQP()\n"
        "s.setup(sp.csc_matrix(np.eye(2)), np.array([-1.0, -1.0]), sp.csc_matrix(np.eye(2)),\n"
        "        np.zeros(2), np.full(2, 0.5), verbose=False, eps_abs=1e-9, eps_rel=1e-9)\n"
        "r = s.solve()\n"
        "print(r.info.status, round(float(r.x[0]), 6), round(float(r.x[1]), 6))\n"
        "import osqp.interface as i\n"
        "e = i.Environment(autoescape=i.select_autoescape())\n"
        "print(type(e).__module__, 'jinja2' in sys.modules)\n"
    )
    assert out.splitlines() == ["False", "solved 0.5 0.5", "jinja2.environment True"]


def test_scipy_doc_notes_skipped_capabilities_kept() -> None:
    code = (
        "import sys\n"
        "{trim}\n"
        "import scipy.special, scipy.interpolate, scipy.spatial.transform\n"
        "from scipy._lib._array_api import xp_capabilities_table as t\n"
        "import scipy.special as s\n"
        "f = next(f for f in t if getattr(f, '__doc__', None))\n"
        "print(len(t), 'Array API Standard Support' in (f.__doc__ or ''))\n"
    )
    trim = "from strep.cli.startup import skip_scipy_doc_notes; skip_scipy_doc_notes()"
    n_plain, noted_plain = _run(code.format(trim="")).split()
    n_trim, noted_trim = _run(code.format(trim=trim)).split()
    assert n_plain == n_trim and int(n_plain) > 0  # the same functions are recorded
    assert noted_plain == "True" and noted_trim == "False"


def test_grounding_submodules_are_imported_on_use() -> None:
    out = _run(
        "import sys\n"
        "import strep.grounding.occupancy\n"
        "print(sorted(m for m in ('cv2', 'PIL', 'strep.grounding.segment') if m in sys.modules))\n"
        "from strep.grounding import ground_target, GroundingError, segment_object\n"
        "from strep.grounding.segment import available_segmenters\n"
        "print('cv2' in sys.modules, 'box_depth' in available_segmenters())\n"
    )
    assert out.splitlines() == ["[]", "True True"]
