"""The open-gripper fit check: the hand and the open jaws against the grasped object's
own cloud (a drawer front beside its handle) and the scene, and grasp selection that
rejects a grasp whose open finger enters the object in favour of one that does not."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from strep.optimize.gripper_fit import (
    box_polytope,
    check_fit,
    gripper_hulls,
    inside_depth,
    openings,
    penetration,
)
from strep.optimize.robot import load_panda
from strep.optimize.select import select_grasp
from strep.optimize.synthetic import placement_reference, top_grasps
from strep.skill.models import GraspUncertainty


@pytest.fixture(scope="module")
def hulls():
    return gripper_hulls(load_panda())


def _plane(centre, normal_axis: int, half: tuple[float, float], step: float = 0.002):
    """Points on an axis-aligned rectangle through ``centre`` (3,), normal along axis."""
    a, b = (k for k in range(3) if k != normal_axis)
    u = np.arange(-half[0], half[0] + 1e-9, step)
    v = np.arange(-half[1], half[1] + 1e-9, step)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    p = np.zeros((uu.size, 3))
    p[:, a], p[:, b] = uu.ravel(), vv.ravel()
    return p + np.asarray(centre, float)


def _drawer(standoff: float = 0.025):
    """A handle along TCP x at the TCP, its front a plane ``standoff`` ahead (TCP z): the
    cloud in the TCP frame of the nominal grasp (jaws across the handle)."""
    front = _plane([0.0, 0.0, standoff], 2, (0.15, 0.06))
    t = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    x = np.arange(-0.06, 0.06, 0.003)
    handle = np.array([[xi, 0.008 * np.cos(a), 0.008 * np.sin(a)] for xi in x for a in t])
    return np.vstack([front, handle])


def _turn(deg: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("x", deg, degrees=True).as_matrix()
    return T


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(-0.05, 0.05), min_size=3, max_size=3),
    st.lists(st.floats(0.005, 0.03), min_size=3, max_size=3),
    st.lists(st.floats(-np.pi, np.pi), min_size=3, max_size=3),
)
def test_inside_depth_of_a_box_is_the_distance_to_its_nearest_face(p, half, rpy) -> None:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
    T[:3, 3] = [0.01, -0.02, 0.03]
    A, b = box_polytope(T, np.array(half))
    local = (np.array(p) - T[:3, 3]) @ T[:3, :3]
    expect = max(0.0, float(np.min(np.array(half) - np.abs(local))))
    assert inside_depth(A, b, np.array([p]))[0] == pytest.approx(expect, abs=1e-12)


def test_the_nominal_handle_grasp_fits_and_the_gripped_handle_never_counts(hulls) -> None:
    cloud = _drawer()
    fit = check_fit(hulls, np.eye(4), 0.08, cloud, None)
    assert fit.fits and fit.own_m == 0.0
    # the handle alone, between jaws nearly closed on it: still nothing "in" the fingers
    handle = cloud[np.abs(cloud[:, 2] - 0.025) > 1e-6]
    assert check_fit(hulls, np.eye(4), 0.02, handle, None).fits


def test_a_grasp_turned_about_the_handle_puts_an_open_finger_into_the_front(hulls) -> None:
    """Turned 20 deg about the handle, the jaws open 80 mm put a finger into the front
    beside the handle (as in the bench's drawer); opened to 40 mm they clear it."""
    cloud = _drawer()
    T = _turn(20.0)
    pts = cloud @ T[:3, :3]  # the cloud seen from the turned TCP, in world = old TCP frame
    wide = check_fit(hulls, np.eye(4), 0.08, pts, None)
    assert not wide.fits and wide.own_link is not None and "finger" in wide.own_link
    assert wide.own_m > 0.003
    assert check_fit(hulls, np.eye(4), 0.04, pts, None).fits


def test_openings_go_from_the_jaw_maximum_down_to_the_part_plus_clearance() -> None:
    unc = GraspUncertainty(
        opening_sigma_deg=3.0,
        approach_sigma_deg=2.0,
        position_sigma_m=0.002,
        depth_noise_m=0.001,
        width_m=0.016,
        width_worst_m=0.018,
    )
    w = openings(unc, 0.08)
    assert w[0] == 0.08 and w == sorted(w, reverse=True)
    assert w[-1] == pytest.approx(0.018 + 2 * (0.008 + 0.004))
    assert openings(None, 0.08) == [0.08]


def test_selection_rejects_a_grasp_whose_open_finger_enters_the_object(hulls) -> None:
    """Two top-down grasps on a small block with a thin fin standing beside it: across
    the fin's side one open finger goes into the fin; turned 90 deg neither finger nor the
    hand touches it. The first is rejected with the reason, the second chosen (without
    the check the cheaper first one was used)."""
    T0 = np.eye(4)
    T0[:3, 3] = [0.45, -0.15, 0.03]
    ref = placement_reference(T0, n_samples=60)
    grasps = top_grasps(T0, 2, height=0.01)  # jaws along world y, then along world x
    block = _plane([0.0, 0.0, 0.0], 2, (0.012, 0.012), step=0.004)
    fin = _plane([0.0, 0.047, 0.01], 1, (0.005, 0.01), step=0.002)  # where a y-finger goes
    points = np.vstack([block, fin])
    kw = dict(object_points_obj=points, table_z=0.0)
    without = select_grasp(ref, grasps, T0, **kw)  # type: ignore[arg-type]
    assert without.candidates[0].feasible
    sel = select_grasp(ref, grasps, T0, check_gripper_fit=True, **kw)  # type: ignore[arg-type]
    first = sel.candidates[0]
    assert not first.feasible and first.status == "gripper_collision"
    assert "finger" in first.violations[0] and "own cloud" in first.violations[0]
    assert sel.chosen == 1 and sel.candidates[1].feasible
    assert sel.candidates[1].gripper_open_m == pytest.approx(0.08)


# ------------------------------------------------------------ after the release


class _Plan:
    """The fields of a plan that the release sweep reads: the TCP lingers at the release
    pose, then moves along world +x past the released object (sampled at 1 cm)."""

    def __init__(self, xs, open_m: float = 0.08) -> None:
        n = len(xs)
        self.t = np.arange(n, dtype=float)
        self.tcp = np.repeat(np.eye(4)[None], n, axis=0)
        self.tcp[:, 0, 3] = xs
        self.gripper = np.full(n, open_m)
        self.object_achieved = np.repeat(np.eye(4)[None], n, axis=0)
        self.release_index = 0
        self.lines: dict = {"retreat": {"direction": "tcp_-z"}}


def test_the_open_hand_sweeping_into_the_released_object_is_found_and_a_longer_retreat_used(
    hulls,
) -> None:
    from strep.plan.release_clearance import EVERY, clear_release, release_sweep

    # a panel of the released object ahead of the TCP's path, at a finger's height
    panel = _plane([0.2, 0.047, 0.0], 0, (0.01, 0.01), step=0.002)
    through = _Plan(np.arange(0.0, 0.3, 0.01 / EVERY))
    short = _Plan(np.arange(0.0, 0.1, 0.01 / EVERY))
    hit = release_sweep(through, hulls, panel, np.eye(4))  # type: ignore[arg-type]
    assert not hit.clear and hit.link is not None and "finger" in hit.link
    assert release_sweep(short, hulls, panel, np.eye(4)).clear  # type: ignore[arg-type]

    def sweep(p):
        return release_sweep(p, hulls, panel, np.eye(4))

    asked: list[float] = []

    def assemble(offset: float):
        asked.append(offset)
        return short

    out = clear_release(through, assemble, 0.1, sweep)  # type: ignore[arg-type]
    assert out is short and asked == [pytest.approx(0.2)]
    assert "lengthened to 0.20 m" in out.lines["retreat"]["released_object_note"]
    # nothing clears it: the first plan is kept and the contact reported
    kept = clear_release(_Plan(through.tcp[:, 0, 3]), lambda o: through, 0.1, sweep)  # type: ignore[arg-type]
    assert kept.lines["retreat"]["released_object_link"] is not None
    assert kept.lines["retreat"]["released_object_note"].startswith("no retreat tried")


# --- the screens that make the check cheap give the check's own answer ------------------


def _brute_penetration(polytopes, points_tcp, side, open_m):
    """:func:`penetration` without the face screen (every point's depth)."""
    best, where = 0.0, None
    for k, (A, b) in enumerate(polytopes):
        pts = points_tcp
        if side[k] != 0:
            pts = pts[side[k] * pts[:, 1] >= 0.5 * open_m]
        d = inside_depth(A, b, pts)
        if d.size and float(d.max()) > best:
            best, where = float(d.max()), k
    return best, where


def _brute_scene(hulls, T, open_m, occupancy):
    """The scene part of :func:`check_fit` with every surface point looked up."""
    pts, idx = hulls.surface_at(open_m)
    sdf, _ = occupancy.distance(pts @ T[:3, :3].T + T[:3, 3], gradient=False)
    k = int(np.argmin(sdf))
    return (-float(sdf[k]), int(idx[k])) if sdf[k] < 0 else (0.0, None)


def _pose(rng: np.random.Generator, near: np.ndarray, spread: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
    T[:3, 3] = near + rng.uniform(-spread, spread, 3)
    return T


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.02, 0.08))
def test_the_face_screen_leaves_the_penetration_unchanged(hulls, seed, open_m) -> None:
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-0.12, 0.12, (3000, 3)) * [1.0, 1.0, 1.5]
    polys = hulls.at_opening(open_m)
    assert penetration(polys, pts, hulls.side, open_m) == _brute_penetration(
        polys, pts, hulls.side, open_m
    )


def _scene(rng: np.random.Generator):
    from strep.grounding.occupancy import distance_field

    box = _plane([0.5, 0.0, 0.05], 2, (0.2, 0.2), step=0.01)
    wall = _plane([0.62, 0.0, 0.2], 0, (0.2, 0.15), step=0.01)
    clutter = rng.uniform([0.4, -0.1, 0.05], [0.6, 0.1, 0.25], (12, 3))
    return distance_field(np.vstack([box, wall, clutter]), voxel_m=0.01)


def test_the_clear_balls_skipped_leave_the_scene_penetration_unchanged(hulls) -> None:
    from strep.optimize.gripper_fit import _scene_penetration

    rng = np.random.default_rng(7)
    occ = _scene(rng)
    cl = hulls.clusters
    inside, skipped = 0, 0
    for _ in range(60):
        T = _pose(rng, np.array([0.5, 0.0, 0.2]), 0.15)
        w = float(rng.uniform(0.02, hulls.jaw_max_m))
        got = _scene_penetration(hulls, T, w, occ)
        assert got == _brute_scene(hulls, T, w, occ)
        inside += got[1] is not None
        dc, _ = occ.distance(to_world(T, cl.centre), gradient=False)
        skipped += int(np.sum(dc - occ.lipschitz * cl.radius > 0.01))
    assert 5 < inside < 55  # both outcomes were exercised
    assert skipped > 0.1 * 60 * cl.radius.size  # and balls were skipped


def test_fits_any_answers_as_the_search_over_openings(hulls) -> None:
    from strep.optimize.gripper_fit import best_opening, fits_any

    rng = np.random.default_rng(3)
    occ = _scene(rng)
    unc = GraspUncertainty(
        opening_sigma_deg=3.0,
        approach_sigma_deg=2.0,
        position_sigma_m=0.002,
        depth_noise_m=0.001,
        width_m=0.016,
        width_worst_m=0.018,
    )
    widths = openings(unc, hulls.jaw_max_m)
    assert len(widths) > 1
    outcomes = set()
    for _ in range(40):
        T = _pose(rng, np.array([0.5, 0.0, 0.2]), 0.12)
        own = to_world(T, _drawer(float(rng.uniform(0.015, 0.04))))
        want = best_opening(hulls, T, widths, own, occ, scene_tol_m=0.005).fit is not None
        assert fits_any(hulls, T, widths, own, occ, scene_tol_m=0.005) == want
        outcomes.add(want)
    assert outcomes == {True, False}


def to_world(T: np.ndarray, points_tcp: np.ndarray) -> np.ndarray:
    return points_tcp @ T[:3, :3].T + T[:3, 3]


@pytest.mark.parametrize("approach_m", [0.1, 0.0])
def test_the_points_left_out_of_the_approach_change_no_depth(hulls, approach_m) -> None:
    """check_fit's own-cloud depth (only the points near the approach are transformed,
    each approach pose once: one when the approach is 0, as the release sweep asks)
    against every point at every one of the ``APPROACH_STEPS`` poses."""
    from strep.optimize.gripper_fit import APPROACH_STEPS, JAW_MARGIN_M, to_tcp

    rng = np.random.default_rng(11)
    seen = 0
    for _ in range(25):
        T = _pose(rng, np.zeros(3), 0.0)
        cloud = np.vstack(
            [_drawer(float(rng.uniform(0.0, 0.05))), rng.uniform(-0.4, 0.4, (1500, 3))]
        )
        own = to_world(T, cloud)
        w = float(rng.uniform(0.02, hulls.jaw_max_m))
        grown = [
            (A, b + (JAW_MARGIN_M if s else 0.0))
            for (A, b), s in zip(hulls.at_opening(w), hulls.side, strict=True)
        ]
        want, want_k = 0.0, None
        for s in np.linspace(0.0, approach_m, APPROACH_STEPS):
            Ts = T.copy()
            Ts[:3, 3] = T[:3, 3] - s * T[:3, 2]
            d, k = _brute_penetration(grown, to_tcp(Ts, own), hulls.side, w)
            if d > want:
                want, want_k = d, k
        fit = check_fit(hulls, T, w, own, None, approach_m=approach_m)
        assert fit.own_m == want
        assert (fit.own_link is None) == (want <= 0.001 or want_k is None)
        assert fit.own_link is None or fit.own_link == hulls.link[want_k]
        seen += want > 0
    assert seen > 5


# --- the former check (d90323e), the reference the faster paths give the answers of ------


def _reference_check_fit(hulls, T, open_m, own, occupancy, approach_m=0.1, own_tol_m=0.001):
    """:func:`check_fit` as it was before the approach's shared parts (d90323e), every
    own-cloud point's depth computed."""
    from strep.optimize.gripper_fit import (
        JAW_MARGIN_M,
        GripperFit,
        _approach_offsets,
        _near_approach,
        _scene_penetration,
        to_tcp,
    )

    grown = [
        (A, b + (JAW_MARGIN_M if s else 0.0))
        for (A, b), s in zip(hulls.at_opening(open_m), hulls.side, strict=True)
    ]
    own_pts = _near_approach(hulls, T, approach_m, own, JAW_MARGIN_M)
    d_own, own_k = 0.0, None
    for s in _approach_offsets(approach_m):
        Ts = T.copy()
        Ts[:3, 3] = T[:3, 3] - s * T[:3, 2]
        d, k = _brute_penetration(grown, to_tcp(Ts, own_pts), hulls.side, open_m)
        if d > d_own:
            d_own, own_k = d, k
    scene, scene_k = 0.0, None
    if occupancy is not None:  # = _brute_scene (test_the_clear_balls_skipped_...)
        scene, scene_k = _scene_penetration(hulls, T, open_m, occupancy)
    own_bad, scene_bad = d_own > own_tol_m, scene > 0.005
    return GripperFit(
        open_m=float(open_m),
        own_m=d_own,
        scene_m=scene,
        own_link=hulls.link[own_k] if own_bad and own_k is not None else None,
        scene_link=hulls.link[scene_k] if scene_bad and scene_k is not None else None,
        fits=not (own_bad or scene_bad),
    )


def _fit_cases(hulls, n: int, seed: int):
    """(T, own cloud, widths): poses around a cluttered scene, a drawer-like cloud."""
    rng = np.random.default_rng(seed)
    unc = GraspUncertainty(
        opening_sigma_deg=3.0,
        approach_sigma_deg=2.0,
        position_sigma_m=0.002,
        depth_noise_m=0.001,
        width_m=0.016,
        width_worst_m=0.018,
    )
    widths = openings(unc, hulls.jaw_max_m)
    for _ in range(n):
        T = _pose(rng, np.array([0.5, 0.0, 0.2]), 0.12)
        yield T, to_world(T, _drawer(float(rng.uniform(0.01, 0.04)))), widths


def test_the_openings_searched_give_the_former_checks_fits(hulls) -> None:
    from strep.optimize.gripper_fit import best_opening

    occ = _scene(np.random.default_rng(3))
    fits = set()
    for T, own, widths in _fit_cases(hulls, 12, 4):
        found = best_opening(hulls, T, widths, own, occ, scene_tol_m=0.005)
        want = []
        for w in widths:
            want.append(_reference_check_fit(hulls, T, w, own, occ))
            assert check_fit(hulls, T, w, own, occ) == want[-1]
            if want[-1].fits:
                break
        assert found.tried == want
        fits.add(found.fit is not None)
    assert fits == {True, False}


def test_fits_any_decided_by_its_bounds_answers_as_the_former_check(hulls, monkeypatch) -> None:
    """Every path of :func:`fits_any` (the hand proven in the scene, the jaws decided
    clear or not from their own points, the exact check) gives the former answer."""
    from strep.optimize import gripper_fit as gf

    seen: dict[str, int] = {}

    def counted(name, fn):
        def wrapper(*a, **k):
            out = fn(*a, **k)
            seen[f"{name}={out}"] = seen.get(f"{name}={out}", 0) + 1
            return out

        return wrapper

    monkeypatch.setattr(gf, "_hand_deeper", counted("hand", gf._hand_deeper))
    monkeypatch.setattr(gf, "_jaws_clear", counted("jaws", gf._jaws_clear))
    occ = _scene(np.random.default_rng(3))
    answers = set()
    for T, own, widths in _fit_cases(hulls, 30, 9):
        want = any(_reference_check_fit(hulls, T, w, own, occ).fits for w in widths)
        assert gf.fits_any(hulls, T, widths, own, occ, scene_tol_m=0.005) == want
        answers.add(want)
    assert not gf.fits_any(hulls, T, widths, own, occ, own_tol_m=-1.0)  # no depth is < 0
    assert answers == {True, False}
    assert {"hand=True", "hand=False", "jaws=True", "jaws=False"} <= set(seen), seen


def test_the_fitter_answers_a_pose_searched_before_from_its_first_search(hulls) -> None:
    from strep.optimize.gripper_fit import best_opening
    from strep.optimize.select import GripperFitter

    occ = _scene(np.random.default_rng(3))
    (T, own, widths), (T2, _, _) = list(_fit_cases(hulls, 2, 5))
    unc = GraspUncertainty(
        opening_sigma_deg=3.0,
        approach_sigma_deg=2.0,
        position_sigma_m=0.002,
        depth_noise_m=0.001,
        width_m=0.016,
        width_worst_m=0.018,
    )
    fitter = GripperFitter(load_panda(), own, occ, 0.005)
    first = fitter.search(T, unc)
    assert first.tried == best_opening(hulls, T, widths, own, occ, own_tol_m=0.002).tried
    assert fitter.search(T.copy(), unc) is first  # the same pose: the first search
    assert fitter.search(T2, unc) is not first
    assert fitter.search(T, None) is not first  # other openings: searched again
