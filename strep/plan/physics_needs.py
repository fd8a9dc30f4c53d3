"""What physics needs from a plan: a grasp that holds, a press that keeps contact, and
compliance where the plan leaves a residual against a fixture.

Decided or checked at compile time from what compile knows: the grounded object cloud
(object frame T^d(0)), the table height under it, the chosen grasp, the plan's object
accelerations, the skill's target geometry and the object's label. The simulation
(:mod:`strep.sim`, docs/sim.md) showed each of them is needed: a grasp on too narrow a
chord slips, a wipe at the demonstrated height presses with ~0 N, a handle path off the
hinge circle fights the hinge.

Every number resting on an assumption (density, friction, foam stiffness, the contact
height's uncertainty) carries the range it is assumed in; a check warns when the
pessimistic end of the range fails and refuses (the candidate is infeasible) only when
even the optimistic end fails. Frames: TCP frame z = approach, y = jaw opening axis;
world z up; metres, kilograms, newtons, seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from strep.optimize.robot import GRIPPER_MAX_OPENING
from strep.skill.geometries import get as get_geometry

G = 9.81
#: Panda hand: continuous grip force, N (data sheet).
GRIP_FORCE_N = 70.0
#: Half extents of a finger pad around the TCP, m: along the TCP x (pad width) and z
#: (pad height); object points inside this slab are what the jaws close on.
PAD_HALF_X_M, PAD_HALF_Z_M = 0.01, 0.012
#: Points a bin of the contact profile needs to count (contact_tilt).
MIN_BIN_POINTS = 3
#: Length of the Panda's fingers above the TCP, m (what the open jaws must clear).
FINGER_LENGTH_M = 0.045
#: Labels of parts on a fixture's joint (the joint carries their weight, not the hand).
ARTICULATED_LABELS = ("drawer", "door", "lid", "handle")
#: Jaw clearance wanted on each side of the object when the open hand goes around it, m.
JAW_CLEARANCE_M = 0.003
#: Density range of a household object's convex hull, kg/m^3 (hollow or foam ~300,
#: a full bottle or fruit ~1000, plus margin).
DENSITY_RANGE = (300.0, 1200.0)
#: Sliding friction between the rubber finger pads and a household surface.
FRICTION_RANGE = (0.5, 1.0)
#: Radius of a finger pad's contact patch, m (its torsional friction's lever).
PATCH_RADIUS_M = 0.005
#: Compliant objects by label word: foam stiffness range k (N/m) and usable travel (m)
#: of a kitchen sponge (~20 kPa polyurethane foam, 2-3 cm thick, ~6 x 9 cm).
FOAM_LABELS = ("sponge", "scrubber", "cleaning pad", "foam")
FOAM_STIFFNESS_RANGE = (3000.0, 8000.0)
FOAM_TRAVEL_M = 0.012
#: Least force a wipe needs to scrub (N; people wipe a table with 5-20 N), and the
#: contact height's uncertainty (1 sigma, m: the table plane and the object's contact
#: offset from depth, ~1 mm noise each).
WIPE_FORCE_MIN_N = 5.0
CONTACT_HEIGHT_SIGMA_M = 0.0015
#: A fixture's reaction the hand may cause by a residual off the fixture's path, N.
FIXTURE_FORCE_TOL_N = 30.0


@dataclass
class Needs:
    """One section of ``plan.json``'s ``physics``: numbers, warnings, refusal."""

    values: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    infeasible: str | None = None


# --------------------------------------------------------------------------- press depth


def is_articulated(label: str, geometry: str) -> bool:
    """Whether the object is a part on a fixture's joint: an articulated geometry (``axis``,
    a hinge) or a label naming such a part (a heuristic: compile has no kinematic model of
    fixtures)."""
    low = label.lower()
    return get_geometry(geometry).articulated or any(word in low for word in ARTICULATED_LABELS)


def is_compliant(label: str) -> bool:
    """Whether the object's label names a compliant (foam) object."""
    low = label.lower()
    return any(word in low for word in FOAM_LABELS)


def press_depth(label: str, geometry: str, requested_m: float | None) -> Needs:
    """The plane rule's press depth (m) and what it presses with.

    Only surface-contact skills (a geometry with ``surface_contact``: ``plane``) press. A
    compliant object is pressed d = F_min / k_lo + 2 sigma deep (``requested_m`` None):
    even the softest foam pushes with F_min when the table is 2 sigma lower than grounded;
    the firmest foam with the table 2 sigma higher pushes k_hi (d + 2 sigma), and
    d + 2 sigma must stay within the foam's travel (else it is pushed through: refused). A
    rigid object is not pressed unless asked (a stiff arm would decide the force): it is
    warned about.
    """
    out = Needs()
    if not get_geometry(geometry).surface_contact:
        out.values = {"applies": False, "depth_m": requested_m or 0.0}
        return out
    compliant = is_compliant(label)
    k_lo, k_hi = FOAM_STIFFNESS_RANGE
    two_sigma = 2.0 * CONTACT_HEIGHT_SIGMA_M
    if not compliant:
        depth = requested_m or 0.0
        out.values = {"applies": True, "compliant": False, "depth_m": depth}
        out.warnings.append(
            f"physics: the plane contact of a rigid {label!r} is position-controlled; its "
            f"force is not known (press depth {depth * 1000:.1f} mm; a stiff arm decides it)"
        )
        return out
    decided = requested_m is None
    depth = WIPE_FORCE_MIN_N / k_lo + two_sigma if decided else float(requested_m or 0.0)
    f_lo = k_lo * max(depth - two_sigma, 0.0)
    f_hi = k_hi * (depth + two_sigma)
    out.values = {
        "applies": True,
        "compliant": True,
        "decided": decided,
        "depth_m": depth,
        "force_range_n": [f_lo, f_hi],
        "assumed": {
            "foam_stiffness_n_per_m": list(FOAM_STIFFNESS_RANGE),
            "foam_travel_m": FOAM_TRAVEL_M,
            "contact_height_sigma_m": CONTACT_HEIGHT_SIGMA_M,
            "wipe_force_min_n": WIPE_FORCE_MIN_N,
        },
    }
    if depth + two_sigma > FOAM_TRAVEL_M:
        out.infeasible = (
            f"physics: press depth {depth * 1000:.1f} mm (+{two_sigma * 1000:.0f} mm of contact "
            f"height uncertainty) is beyond the {label}'s {FOAM_TRAVEL_M * 1000:.0f} mm of foam"
        )
    elif f_lo < WIPE_FORCE_MIN_N - 1e-9:
        out.warnings.append(
            f"physics: press depth {depth * 1000:.1f} mm may lose contact: with the softest "
            f"foam and the table {two_sigma * 1000:.0f} mm lower the {label} pushes "
            f"{f_lo:.1f} N (< {WIPE_FORCE_MIN_N:.0f} N)"
        )
    return out


# --------------------------------------------------------------------------- grasp


def jaw_width(points_tcp: np.ndarray) -> tuple[float, float, int]:
    """Object width across the open jaws (m): (visible extent, symmetric estimate, points
    between the pads).

    ``points_tcp`` (K, 3): the object cloud in the grasp's TCP frame. The open jaws must
    go around every point between the fingers: |x| <= PAD_HALF_X_M, from FINGER_LENGTH_M
    above the TCP (z < 0) to the pads' lower edge (z = PAD_HALF_Z_M). Of those, the
    visible extent along y is a lower bound (the far side may be hidden) and 2 max |y|
    the width if the grasp is centred on the object (the grounding centres it). The
    count is of the points between the pads themselves (|z| <= PAD_HALF_Z_M); none there
    with points above them means the pads close below what the camera sees (the object
    is assumed to extend down to the table, as for its volume).
    """
    p = np.asarray(points_tcp, float)
    col = (np.abs(p[:, 0]) <= PAD_HALF_X_M) & (p[:, 2] >= -FINGER_LENGTH_M)
    col &= p[:, 2] <= PAD_HALF_Z_M
    pads = col & (np.abs(p[:, 2]) <= PAD_HALF_Z_M)
    if not np.any(col):
        return 0.0, 0.0, 0
    y = p[col, 1]
    extent = float(y.max() - y.min())
    return extent, max(extent, 2.0 * float(np.abs(y).max())), int(pads.sum())


def contact_tilt(points_tcp: np.ndarray, bin_m: float = 0.002) -> float:
    """tan of the contact normal's tilt from the jaw axis in the pads' plane (TCP x-y).

    The object's half-width profile h(x) = max |y| of the cloud's points in the pads'
    z-slab, in ``bin_m`` bins of x: the pads touch where h is largest over their width
    (|x| <= PAD_HALF_X_M). Where that is inside the pad the surface there is parallel
    to it (tilt 0); at the pad's edge, the pads close on a chord off the object's widest
    section and the normal leans by |dh/dx| there (a round cap gripped off its axis; a
    flat face has dh/dx = 0). A bin counts as filled only with ``MIN_BIN_POINTS`` points
    (the max of one or two noisy points is no profile: a 2 mm depth noise on a sparse
    cloud, e.g. a door handle's ~15 points in a 2000-point door, made "leans" of 60-70
    deg out of a centred grasp). Returns 0 when too few bins are filled to tell.
    """
    p = np.asarray(points_tcp, float)
    p = p[np.abs(p[:, 2]) <= PAD_HALF_Z_M]
    reach = PAD_HALF_X_M + 2 * bin_m
    p = p[np.abs(p[:, 0]) <= reach]
    if p.shape[0] < 3:
        return 0.0
    edges = np.arange(-reach, reach + bin_m / 2, bin_m)
    idx = np.clip(np.digitize(p[:, 0], edges) - 1, 0, len(edges) - 2)
    h = np.full(len(edges) - 1, np.nan)
    for k in np.unique(idx):
        in_bin = idx == k
        if int(in_bin.sum()) >= MIN_BIN_POINTS:
            h[k] = np.abs(p[in_bin, 1]).max()
    centres = (edges[:-1] + edges[1:]) / 2
    pad = np.abs(centres) <= PAD_HALF_X_M
    if np.count_nonzero(pad & np.isfinite(h)) < 2:
        return 0.0
    k = int(np.nanargmax(np.where(pad, h, np.nan)))
    inside = [j for j in (k - 1, k + 1) if 0 <= j < len(h) and pad[j] and np.isfinite(h[j])]
    if not inside:
        return 0.0
    j = inside[0]
    # at the pad's edge the profile falls toward the pad's centre: its slope is the lean
    at_edge = not (abs(centres[k]) < PAD_HALF_X_M - bin_m)
    if not at_edge:
        return 0.0
    return float(abs(h[k] - h[j]) / abs(centres[k] - centres[j]))


def hull_volume(points_world: np.ndarray, table_z: float) -> tuple[float, np.ndarray]:
    """Volume (m^3) and centroid (3,) of the hull of the cloud and its table footprint.

    The object rests on the table: its points projected onto z = ``table_z`` close the
    hull from below (the part the camera does not see).
    """
    from scipy.spatial import ConvexHull, QhullError

    p = np.asarray(points_world, float)
    foot = p.copy()
    foot[:, 2] = table_z
    allp = np.concatenate([p, foot])
    try:
        hull = ConvexHull(allp)
    except (QhullError, ValueError):
        return 0.0, p.mean(axis=0)
    # centroid of the hull's solid: volume-weighted tetrahedra from an interior point
    c0 = allp[hull.vertices].mean(axis=0)
    tets = allp[hull.simplices]  # (F, 3, 3)
    vols = np.abs(
        np.einsum("ij,ij->i", tets[:, 0] - c0, np.cross(tets[:, 1] - c0, tets[:, 2] - c0))
    )
    vols /= 6.0
    cent = ((tets.sum(axis=1) + c0) / 4.0 * vols[:, None]).sum(axis=0) / max(vols.sum(), 1e-12)
    return float(hull.volume), cent


def grasp_needs(
    points_world: np.ndarray,
    table_z: float,
    T_world_tcp: np.ndarray,
    tcp_held: np.ndarray,
    dt: float,
    *,
    open_m: float = GRIPPER_MAX_OPENING,
    label: str = "object",
    carried: bool = True,
) -> Needs:
    """Jaw margin, grip force and grip torque of a grasp (see the module docstring).

    ``points_world`` (K, 3) the object cloud at the grasp, ``T_world_tcp`` (4, 4) the
    grasp, ``tcp_held`` (N, 3) TCP positions while the object is held, sampled every
    ``dt`` s (for the peak acceleration a). Needed squeeze: F = m (g + a) / (2 mu);
    torque about the jaw axis: m g r (r the hull centroid's lever about it) against the
    two patches' torsional friction 2 (2/3) mu F_grip R. ``carried`` False (a part on a
    fixture's joint, which carries its weight): the weight checks are reported, not made.
    """
    out = Needs()
    T_tcp_world = np.linalg.inv(T_world_tcp)
    p_tcp = points_world @ T_tcp_world[:3, :3].T + T_tcp_world[:3, 3]
    visible, width, n_between = jaw_width(p_tcp)
    tilt = contact_tilt(p_tcp)
    load = _grasp_load(points_world, table_z, T_world_tcp, T_tcp_world, tcp_held, dt)
    out.values = {
        "width_m": width,
        "width_visible_m": visible,
        "contact_tilt_tan": tilt,
        "points_between_jaws": n_between,
        "open_m": open_m,
        "margin_m": open_m - width,
        "volume_m3": load.volume_m3,
        "mass_range_kg": [load.m_lo, load.m_hi],
        "acceleration_p99_mps2": load.acc,
        "grip_force_needed_n": [load.f_lo, load.f_hi],
        "grip_force_available_n": GRIP_FORCE_N,
        "grip_torque_needed_nm": load.torque_per_kg * load.m_hi,
        "grip_torque_available_nm": load.torque_cap,
        "assumed": {
            "density_kg_m3": list(DENSITY_RANGE),
            "friction": list(FRICTION_RANGE),
            "patch_radius_m": PATCH_RADIUS_M,
        },
    }
    if not _jaw_checks(out, label, open_m, visible, width, tilt):
        return out
    if not carried:
        out.values["carried"] = False
        return out
    _weight_checks(out, label, load)
    return out


@dataclass(frozen=True)
class _GraspLoad:
    """What holding the object asks of the hand, at the ends of the assumed ranges: hull
    volume (m^3), mass range (kg), 99th-percentile TCP acceleration a (m/s^2), squeeze
    range F (N), gravity torque about the jaw axis per kg of mass (N m / kg) with its
    lever r (world, m), and the pads' torsional friction cap (N m)."""

    volume_m3: float
    m_lo: float
    m_hi: float
    acc: float
    f_lo: float
    f_hi: float
    torque_per_kg: float
    lever: np.ndarray
    torque_cap: float


def _grasp_load(
    points_world: np.ndarray,
    table_z: float,
    T_world_tcp: np.ndarray,
    T_tcp_world: np.ndarray,
    tcp_held: np.ndarray,
    dt: float,
) -> _GraspLoad:
    """The :class:`_GraspLoad` of a grasp (formulas in :func:`grasp_needs`)."""
    vol, centroid = hull_volume(points_world, table_z)
    m_lo, m_hi = (d * vol for d in DENSITY_RANGE)
    mu_lo, mu_hi = FRICTION_RANGE
    acc = 0.0
    if tcp_held.shape[0] >= 3:
        a = np.diff(np.asarray(tcp_held, float), n=2, axis=0) / dt**2
        acc = float(np.percentile(np.linalg.norm(a, axis=1), 99))
    f_hi = m_hi * (G + acc) / (2.0 * mu_lo)  # F = m (g + a) / (2 mu)
    f_lo = m_lo * (G + acc) / (2.0 * mu_hi)
    c_tcp = T_tcp_world[:3, :3] @ centroid + T_tcp_world[:3, 3]
    y_world = T_world_tcp[:3, 1]
    # torque of gravity about the jaw axis: |y . (r x m g)|, r from the axis to the centroid
    r = T_world_tcp[:3, :3] @ np.array([c_tcp[0], 0.0, c_tcp[2]])
    torque_per_kg = abs(float(y_world @ np.cross(r, [0.0, 0.0, -G])))
    torque_cap = 2.0 * (2.0 / 3.0) * mu_lo * GRIP_FORCE_N * PATCH_RADIUS_M
    return _GraspLoad(
        vol,
        m_lo,
        m_hi,
        acc,
        f_hi=f_hi,
        f_lo=f_lo,
        torque_per_kg=torque_per_kg,
        lever=r,
        torque_cap=torque_cap,
    )


def _jaw_checks(
    out: Needs, label: str, open_m: float, visible: float, width: float, tilt: float
) -> bool:
    """The jaws against the object's width and contact profile: warnings into ``out``, or
    ``out.infeasible`` and False when the jaws cannot hold it at all."""
    mu_lo, mu_hi = FRICTION_RANGE
    if width == 0.0:
        out.warnings.append(
            f"physics: no point of the {label}'s cloud lies between the fingers: the jaws "
            "may close on nothing"
        )
    if visible >= open_m:
        out.infeasible = (
            f"physics: the {label} is {visible * 1000:.0f} mm wide across the jaws at the "
            f"grasp; they open {open_m * 1000:.0f} mm"
        )
        return False
    if tilt > mu_hi:
        out.infeasible = (
            f"physics: the jaws close on a chord off the {label}'s widest section: the "
            f"contact normals lean {np.degrees(np.arctan(tilt)):.0f} deg from the jaw axis, "
            f"outside the friction cone (mu <= {mu_hi}); it would squirt out"
        )
        return False
    if tilt > mu_lo:
        out.warnings.append(
            f"physics: the {label} may squirt out of the jaws: the contact normals lean "
            f"{np.degrees(np.arctan(tilt)):.0f} deg from the jaw axis (friction {mu_lo} holds "
            f"{np.degrees(np.arctan(mu_lo)):.0f} deg)"
        )
    if open_m - width < 2.0 * JAW_CLEARANCE_M:
        out.warnings.append(
            f"physics: the open jaws clear the {label} ({width * 1000:.0f} mm) by only "
            f"{(open_m - width) * 1000:.1f} mm (want {2 * JAW_CLEARANCE_M * 1000:.0f} mm)"
        )
    return True


def _weight_checks(out: Needs, label: str, load: _GraspLoad) -> None:
    """Squeeze and torque needed to carry the object against what the hand gives:
    ``out.infeasible`` when even the lightest object slips, warnings otherwise."""
    mu_lo = FRICTION_RANGE[0]
    acc, m_lo, m_hi = load.acc, load.m_lo, load.m_hi
    if load.f_lo > GRIP_FORCE_N:
        out.infeasible = (
            f"physics: holding the {label} (>= {m_lo:.2f} kg at {acc:.1f} m/s^2) needs >= "
            f"{load.f_lo:.0f} N of squeeze; the hand gives {GRIP_FORCE_N:.0f} N"
        )
    elif load.f_hi > GRIP_FORCE_N:
        out.warnings.append(
            f"physics: the {label} may slip: up to {m_hi:.2f} kg at {acc:.1f} m/s^2 with "
            f"friction {mu_lo} needs {load.f_hi:.0f} N of squeeze (the hand gives "
            f"{GRIP_FORCE_N:.0f} N)"
        )
    torque = load.torque_per_kg * m_hi
    if torque > load.torque_cap:
        out.warnings.append(
            f"physics: the {label} may turn in the jaws: its weight "
            f"{np.linalg.norm(load.lever) * 1000:.0f} mm off the jaw axis needs up to "
            f"{torque:.2f} N m; the pads hold {load.torque_cap:.2f} N m"
        )


# --------------------------------------------------------------------------- compliance


def compliance_needs(residual_m: float, geometry: str) -> Needs:
    """Compliance for an articulated (axis) phase: the largest Cartesian stiffness (N/m)
    that keeps the fixture's reaction to the plan's residual ``residual_m`` (the object
    path's largest deviation from its reference) within FIXTURE_FORCE_TOL_N."""
    out = Needs()
    if not get_geometry(geometry).articulated:
        out.values = {"applies": False}
        return out
    k_max = FIXTURE_FORCE_TOL_N / max(residual_m, 1e-4)
    out.values = {
        "applies": True,
        "residual_m": residual_m,
        "fixture_force_tol_n": FIXTURE_FORCE_TOL_N,
        "stiffness_max_n_per_m": k_max,
    }
    if residual_m > 0.005:
        out.warnings.append(
            f"physics: the handle path leaves its reference by {residual_m * 1000:.1f} mm; "
            f"the arm must yield (Cartesian stiffness <= {k_max:.0f} N/m) or the fixture "
            f"pushes back with more than {FIXTURE_FORCE_TOL_N:.0f} N"
        )
    return out


def as_record(**sections: Needs) -> dict[str, Any]:
    """plan.json's ``physics``: each section's values, all warnings, any refusal."""
    rec: dict[str, Any] = {k: v.values for k, v in sections.items()}
    rec["warnings"] = [w for v in sections.values() for w in v.warnings]
    rec["infeasible"] = [v.infeasible for v in sections.values() if v.infeasible]
    return rec


__all__ = [
    "Needs",
    "as_record",
    "compliance_needs",
    "contact_tilt",
    "grasp_needs",
    "hull_volume",
    "is_articulated",
    "is_compliant",
    "jaw_width",
    "press_depth",
]
