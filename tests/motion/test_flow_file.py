"""flow.npz reading, validation and writing (SPEC section 4)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from strep.errors import StrepInputError
from strep.motion.flow import Flow, load_flow, save_flow


def _arrays(T: int = 5, P: int = 7) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {
        "uv": rng.uniform(0, 100, (T, P, 2)).astype(np.float32),
        "points": rng.uniform(0.5, 1.5, (T, P, 3)).astype(np.float32),
        "visible": rng.random((T, P)) > 0.2,
        "fps": np.float64(24.0),
    }


def test_roundtrip(tmp_path: Path) -> None:
    a = _arrays()
    flow = Flow(uv=a["uv"], points=a["points"], visible=a["visible"], fps=24.0, metric=True)
    save_flow(tmp_path / "flow.npz", flow)
    back = load_flow(tmp_path / "flow.npz")
    np.testing.assert_array_equal(back.visible, flow.visible)
    np.testing.assert_array_equal(back.uv[flow.visible], flow.uv[flow.visible])
    np.testing.assert_array_equal(back.points[flow.visible], flow.points[flow.visible])
    assert back.fps == 24.0 and back.metric is True
    assert back.uv.dtype == np.float32 and back.n_frames == 5 and back.n_tracks == 7
    assert list(tmp_path.iterdir()) == [tmp_path / "flow.npz"]  # no temporary left


def test_metric_defaults_to_false_and_float64_is_accepted(tmp_path: Path) -> None:
    a = _arrays()
    a["points"] = a["points"].astype(np.float64)
    np.savez(tmp_path / "f.npz", **a)
    flow = load_flow(tmp_path / "f.npz")
    assert flow.metric is False and flow.points.dtype == np.float32


def test_nan_at_invisible_entries_is_fine_but_not_at_visible(tmp_path: Path) -> None:
    a = _arrays()
    a["visible"][2, 3] = False
    a["points"][2, 3] = np.nan
    np.savez(tmp_path / "ok.npz", **a)
    assert np.isfinite(load_flow(tmp_path / "ok.npz").points).all()
    a["visible"][2, 3] = True
    np.savez(tmp_path / "bad.npz", **a)
    with pytest.raises(StrepInputError, match=r"'points' has 1 non-finite .* frame 2, track 3"):
        load_flow(tmp_path / "bad.npz")


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda a: a.pop("uv"), "missing array 'uv'"),
        (lambda a: a.pop("fps"), "missing array 'fps'"),
        (lambda a: a.update(points=a["points"][:, :, :2]), r"'points' must have shape \(T, P, 3\)"),
        (lambda a: a.update(visible=a["visible"][:4]), r"'visible' must have shape \(T, P\)"),
        (lambda a: a.update(uv=a["uv"][..., 0]), r"'uv' must have shape \(T, P, 2\)"),
        (lambda a: a.update(visible=a["visible"].astype(np.uint8)), "'visible' must be bool"),
        (lambda a: a.update(uv=a["uv"].astype(np.int32)), "'uv' must be float32"),
        (lambda a: a.update(fps=np.float64(0.0)), "'fps' must be a positive number"),
        (lambda a: a.update(fps=np.array([24.0, 30.0])), "'fps' must be a scalar"),
        (lambda a: a.update(metric=np.array(1)), "'metric' must be a scalar bool"),
    ],
)
def test_bad_files_name_the_array(tmp_path: Path, edit, message: str) -> None:  # type: ignore[no-untyped-def]
    a = _arrays()
    edit(a)
    np.savez(tmp_path / "flow.npz", **a)
    with pytest.raises(StrepInputError, match=message) as err:
        load_flow(tmp_path / "flow.npz")
    assert "flow.npz" in str(err.value)


def test_missing_and_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(StrepInputError, match="not found"):
        load_flow(tmp_path / "nope.npz")
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(StrepInputError, match=r"not a readable \.npz"):
        load_flow(tmp_path / "junk.npz")
