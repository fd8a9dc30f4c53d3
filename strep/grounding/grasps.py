"""Grasp candidates from the VLM grasp proposals (paper Sec. III.C, grasp grounding).

For proposal i: the anchor pixel is back-projected to p_i (robust depth from the
object's own readings); a plane fitted to the object points within 6 px of the anchor
gives the local normal n_i, oriented toward the camera (outward). The pointing mode
sets z_i = [0, 0, -1] (down) or z_i = -n_i (inward). The opening cue — the normal, or
the difference of the two lifted pixels — projected perpendicular to z_i and
normalised gives y_i; R_i = [y_i x z_i, y_i, z_i] (TCP frame: approach z, jaws open
along y). Each pose also appears rotated 180 deg about z_i, so three proposals give
up to six candidates.

TCP position (the grasp centre, ``panda_hand_tcp`` sits between the fingertips):

* down: p_i lowered along z_i by ``min(2 cm, half the anchor's height above the
  table)`` so the fingers close around the top of the object;
* inward: p_i moved along z_i by half the object's thickness (the larger of the
  visible extent of the object cloud along z_i and the width across y_i), at most
  4 cm — for a cylinder grasped from the side this is its axis;
* both: shifted along y_i to the middle of the object's extent across the jaws.

``width_m`` is that extent: the 2nd-98th percentile spread along y_i of the object
points between the fingers (within 1.5 cm of the jaw plane along x_i and along the
finger length on z_i).

Rejected, with a reason (``feasible=False``): an anchor off the image, off the object
segment, without depth, or on the table plane; an opening cue within 25 deg of z_i
(or whose pixels have no depth); a width beyond the 0.08 m jaws.

Every candidate that lifts carries a :class:`GraspUncertainty` (1 sigma, TCP axes):

* ``opening_sigma_deg`` — the opening direction's angle about z_i. Pixel cue: the
  chain pixels -> y_i is differentiated numerically, each of the four pixel coordinates
  moved by +-``CUE_NOISE_PX`` (2 px), the angle changes added in quadrature (two
  pixels 4 px apart give ~40 deg, 40 px apart ~4 deg); when the lifted pixels decide
  (jaw plane seen edge-on) the depth noise at both pixels over their 3D distance is
  added. Normal cue: the normal's tilt over sin(angle between n_i and z_i). In both,
  the approach's own tilt enters through the projection.
* ``approach_sigma_deg`` — 0 for ``down`` (a fixed direction); for ``inward`` the tilt
  sigma of the fitted normal, ``atan(s / sqrt(N lambda_min))`` for N points with
  residual spread s (at least the scene's depth noise) and smallest in-plane variance
  lambda_min; 30 deg when too few points fitted (the camera direction stands in).
* ``position_sigma_m`` — the anchor: depth noise along the ray, the pointing noise
  ``CUE_NOISE_PX z / f`` across it.
* ``width_worst_m`` / ``jaw_margin_m`` — the width across the jaws with y_i turned by
  up to 2 sigma (capped at 45 deg) about z_i, and the 0.08 m jaw range minus it.
* ``along_m`` — how far the TCP can slide along x_i and keep both finger pads on the
  object (the 2-98 percentile extent of the object between the jaws, at most 3 cm).

It is ``ill_posed`` when a direction's sigma exceeds ``ILL_POSED_SIGMA_DEG`` (15 deg)
or the jaws may not fit (``jaw_margin_m < 0``); ``why`` says which, in words.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from strep.geometry.target import matrix_to_pose
from strep.grounding.errors import GroundingError
from strep.grounding.fitting import fit_plane_ransac
from strep.grounding.frames import object_cloud
from strep.grounding.lift import camera_position, check_pixel, lift_pixel, pixel_depth, world_image
from strep.grounding.memo import digest, scene_digest
from strep.grounding.table import TablePlane, table_plane
from strep.optimize.robot import GRIPPER_MAX_OPENING
from strep.scene import Scene
from strep.skill.models import (
    GraspCandidateRecord,
    GraspProposal,
    GraspReply,
    GraspUncertainty,
    PixelsOpening,
)
from strep.vocab import Pointing

#: Panda jaw opening [m] (the Panda's, in its one home: strep.optimize.robot).
MAX_WIDTH_M = GRIPPER_MAX_OPENING
#: How far a down grasp goes below the anchor at most [m].
DOWN_DEPTH_M = 0.02
#: Deepest inward grasp centre [m].
MAX_INWARD_DEPTH_M = 0.04
#: Finger pad length along the approach [m], half-width of the pads across x [m].
PAD_LENGTH_M = 0.015
PAD_HALF_M = 0.012
#: Opening cues closer than this to the approach axis are degenerate [deg].
MIN_OPENING_ANGLE_DEG = 25.0
#: Anchors lower than this above the table are on the table [m].
MIN_ANCHOR_HEIGHT_M = 0.008
#: Pointing noise of a VLM's pixel cues, 1 sigma per coordinate [px] (the world's oracle
#: draws 1.5 px and rounds; a real VLM points worse).
CUE_NOISE_PX = 2.0
#: A direction less certain than this (1 sigma) makes a grasp ill-posed [deg].
ILL_POSED_SIGMA_DEG = 15.0
#: The sigma given to a direction the cues do not determine at all [deg].
MAX_SIGMA_DEG = 90.0
#: Normal of a patch too small to fit (the camera direction stands in) [deg].
UNFITTED_NORMAL_SIGMA_DEG = 30.0
#: Slide along the gripped part considered at most [m].
MAX_ALONG_M = 0.03


@dataclass(frozen=True)
class GraspCandidate:
    """One candidate TCP pose ``T_world_tcp`` (4, 4) or None when the proposal is unusable.

    ``proposal``: index of the VLM proposal; ``flipped``: rotated 180 deg about z;
    ``width_m``: object width across the jaws [m] (None if not measured);
    ``anchor_world`` p_i and ``normal`` n_i (world) when the anchor lifted;
    ``uncertainty`` how well the cues determine it (None when it did not lift).
    """

    proposal: int
    flipped: bool
    T_world_tcp: np.ndarray | None
    feasible: bool
    reason: str | None
    width_m: float | None
    anchor_world: np.ndarray | None = None
    normal: np.ndarray | None = None
    uncertainty: GraspUncertainty | None = None

    def to_record(self) -> GraspCandidateRecord:
        """The file form stored in ``deployment.yaml``."""
        pose = None if self.T_world_tcp is None else matrix_to_pose(self.T_world_tcp)
        return GraspCandidateRecord(
            proposal=self.proposal,
            flipped=self.flipped,
            pose=pose,
            feasible=self.feasible,
            reason=self.reason,
            uncertainty=self.uncertainty,
        )


class _Reject(Exception):
    def __init__(self, reason: str, **partial: object) -> None:
        super().__init__(reason)
        self.reason = reason
        self.partial = partial


def _grasps_key(scene: Scene, reply: GraspReply, object_mask: np.ndarray) -> str:
    mask = np.asarray(object_mask, dtype=bool)
    return digest("grasps", scene_digest(scene), mask, reply.model_dump_json())


def grasps_job(
    scene: Scene, reply: GraspReply, object_mask: np.ndarray
) -> tuple[str, list[GraspCandidate]]:
    """(key, candidates) of ``grasp_candidates(scene, reply, object_mask)`` (the
    prefetch child's job, :mod:`strep.grounding.prefetch`; raises as it does)."""
    return _grasps_key(scene, reply, object_mask), grasp_candidates(scene, reply, object_mask)


def _prefetched(
    scene: Scene, reply: GraspReply, object_mask: np.ndarray
) -> list[GraspCandidate] | None:
    """The candidates the prefetch child computed for these inputs, if they arrived."""
    from strep.grounding import prefetch

    got = prefetch.take(_grasps_key(scene, reply, object_mask))
    return None if got is prefetch.MISSING else list(got)


def grasp_candidates(
    scene: Scene,
    reply: GraspReply,
    object_mask: np.ndarray,
    *,
    table_point: np.ndarray | None = None,
    table_normal: np.ndarray | None = None,
) -> list[GraspCandidate]:
    """Two candidates (plain, flipped) per proposal, in proposal order.

    ``object_mask`` (H, W) bool: the manipulated object's segment in ``scene``;
    ``table_point`` (3,) [m] and ``table_normal`` (3,), world frame, give the supporting
    plane (estimated from the depth when both are None). Each candidate's ``T_world_tcp``
    is a ``panda_hand_tcp`` pose (4, 4) in the world frame, metres. Without a table given,
    a compile's prefetch child may have computed them ahead (:func:`grasps_job`).
    """
    if table_point is None and table_normal is None:
        ahead = _prefetched(scene, reply, object_mask)
        if ahead is not None:
            return ahead
    mask = np.asarray(object_mask, dtype=bool)
    if mask.shape != scene.depth.shape:
        raise GroundingError(
            "object mask", f"shape {mask.shape} does not match the {scene.depth.shape} depth image"
        )
    if (table_point is None) != (table_normal is None):
        raise GroundingError("table plane", "give both table_point and table_normal, or neither")
    if table_point is not None and table_normal is not None:
        n = np.asarray(table_normal, float)
        n = n / np.linalg.norm(n)
        plane = TablePlane(np.asarray(table_point, float), n if n[2] >= 0 else -n, 0.002)
    else:
        plane = table_plane(scene)
    cloud = object_cloud(scene, mask, cue="object mask")
    out: list[GraspCandidate] = []
    for i, prop in enumerate(reply.proposals):
        try:
            T, width, p, n, unc = _grasp(
                scene, prop, mask, cloud, plane, cue=f"grasps.proposals[{i}]"
            )
        except _Reject as rej:
            for flipped in (False, True):
                T_part = rej.partial.get("T")
                if isinstance(T_part, np.ndarray) and flipped:
                    T_part = _flip(T_part)
                out.append(
                    GraspCandidate(
                        proposal=i,
                        flipped=flipped,
                        T_world_tcp=T_part if isinstance(T_part, np.ndarray) else None,
                        feasible=False,
                        reason=rej.reason,
                        width_m=_opt_float(rej.partial.get("width")),
                        anchor_world=_opt_arr(rej.partial.get("p")),
                        normal=_opt_arr(rej.partial.get("n")),
                        uncertainty=_opt_unc(rej.partial.get("unc")),
                    )
                )
            continue
        for flipped in (False, True):
            out.append(
                GraspCandidate(
                    proposal=i,
                    flipped=flipped,
                    T_world_tcp=_flip(T) if flipped else T,
                    feasible=True,
                    reason=None,
                    width_m=width,
                    anchor_world=p,
                    normal=n,
                    uncertainty=unc,
                )
            )
    return out


def _opt_float(x: object) -> float | None:
    return None if x is None else float(x)  # type: ignore[arg-type]


def _opt_arr(x: object) -> np.ndarray | None:
    return x if isinstance(x, np.ndarray) else None


def _opt_unc(x: object) -> GraspUncertainty | None:
    return x if isinstance(x, GraspUncertainty) else None


def _flip(T: np.ndarray) -> np.ndarray:
    """Rotate 180 deg about the TCP z axis: [x, y, z] -> [-x, -y, z]."""
    F = T.copy()
    F[:3, 0] *= -1.0
    F[:3, 1] *= -1.0
    return F


def _grasp(
    scene: Scene,
    prop: GraspProposal,
    mask: np.ndarray,
    cloud: np.ndarray,
    plane: TablePlane,
    *,
    cue: str,
) -> tuple[np.ndarray, float | None, np.ndarray, np.ndarray, GraspUncertainty]:
    """(T_world_tcp (4, 4), width across the jaws m or None, p_i, n_i, uncertainty) of one
    proposal (the module docstring's construction); raises :class:`_Reject`."""
    uv, z_anchor, p, h = _anchor(scene, prop, mask, plane, cue=cue)
    noise = max(float(plane.noise_m), 1e-4)  # the scene's depth noise [m]
    n, n_sigma = _local_normal(scene, uv, mask, p, noise)  # n_i, toward the camera
    down = prop.pointing is Pointing.down
    z = np.array([0.0, 0.0, -1.0]) if down else -n  # z_i
    y = _jaw_axis(scene, prop, p, z, n, cue=cue)
    fr = _JawFrame(p=p, x=np.cross(y, z), y=y, z=z, rel=cloud - p)
    width, mid, depth, band = _pads(fr, h, down)
    T = _tcp_pose(fr, p + depth * z + mid * y, plane)

    # --- how well the cues determine this grasp
    opening_sigma, sep_px = _opening_sigma(scene, prop, p, z, n, y, n_sigma, noise, cue=cue)
    f = 0.5 * (scene.camera.fx + scene.camera.fy)
    unc = _uncertainty(
        opening_sigma=opening_sigma,
        approach_sigma=0.0 if down else n_sigma,
        position_sigma=float(np.hypot(noise, CUE_NOISE_PX * float(z_anchor) / f)),
        sep_px=sep_px,
        noise=noise,
        width=width,
        width_worst=_worst_width(fr, band, width, opening_sigma),
        along=_along_range(fr.rel - mid * y, fr.x, y, band, width),
    )
    if width is not None and width > MAX_WIDTH_M:
        raise _Reject(
            f"{cue}: the object is {width:.3f} m wide across the opening direction, beyond the "
            f"{MAX_WIDTH_M:.2f} m jaws",
            T=T,
            width=width,
            p=p,
            n=n,
            unc=unc,
        )
    return T, width, p, n, unc


def _anchor(
    scene: Scene, prop: GraspProposal, mask: np.ndarray, plane: TablePlane, *, cue: str
) -> tuple[np.ndarray, float, np.ndarray, float]:
    """(pixel snapped onto the object, its depth m, p_i world, p_i's height above the
    table m); rejects an anchor off the image or the object, without depth or on the
    table."""
    try:
        uv = check_pixel(scene, prop.anchor, cue=f"{cue}.anchor")
    except GroundingError as exc:
        raise _Reject(str(exc)) from None
    uv = _snap_to_mask(uv, mask, cue=cue)
    z_anchor = pixel_depth(scene, uv, radius_px=4, mask=mask)
    if z_anchor is None:
        raise _Reject(f"{cue}.anchor: no depth reading on the object near the anchor")
    p = np.asarray(scene.camera.pixels_to_world(uv, np.asarray(z_anchor)), dtype=float)  # p_i
    h = float(plane.height(p))
    if h < max(MIN_ANCHOR_HEIGHT_M, 4 * plane.noise_m):
        raise _Reject(
            f"{cue}.anchor: lies on the table plane (height {h * 1000:.1f} mm), not on the object",
            p=p,
        )
    return uv, z_anchor, p, h


@dataclass(frozen=True)
class _JawFrame:
    """The grasp's axes at the anchor p_i (world): x_i, y_i (jaw opening), z_i (approach),
    and the object cloud relative to p_i, ``rel`` (K, 3) m."""

    p: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    rel: np.ndarray

    def extent_across(
        self, xx: np.ndarray, yy: np.ndarray, band: np.ndarray
    ) -> tuple[float | None, float]:
        """(extent, midpoint) along ``yy`` of the object between the finger pads (the slab
        of +-PAD_HALF_M along ``xx``) within ``band``."""
        rel = self.rel
        return _extent((rel @ yy)[(np.abs(rel @ xx) < PAD_HALF_M) & band])


def _pads(fr: _JawFrame, h: float, down: bool) -> tuple[float | None, float, float, np.ndarray]:
    """(width across the jaws m or None, its midpoint along y_i m, depth of the grasp
    centre along z_i m, the cloud points along the finger length): a down grasp goes
    ``min(DOWN_DEPTH_M, h / 2)`` below the anchor, an inward one half the width."""
    az = fr.rel @ fr.z
    if down:
        depth = min(DOWN_DEPTH_M, 0.5 * h)
        # from the anchor's surface down to the pads: the top face shows the full width
        band = (az > -0.005) & (az < depth + 0.01)
        width, mid = fr.extent_across(fr.x, fr.y, band)
    else:
        # the visible cloud has no back side: take the depth from the width, as for a
        # cylinder or handle, whose axis lies half its width behind the anchor
        depth = 0.0
        band = (az > 0.005 - PAD_LENGTH_M) & (az < 0.015)
        width, mid = fr.extent_across(fr.x, fr.y, band)
        for _ in range(2):
            if width is None:
                break
            depth = min(0.5 * min(width, MAX_WIDTH_M), MAX_INWARD_DEPTH_M)
            band = (az > depth - PAD_LENGTH_M) & (az < depth + 0.01)
            width, mid = fr.extent_across(fr.x, fr.y, band)
    return width, mid, depth, band


def _tcp_pose(fr: _JawFrame, centre: np.ndarray, plane: TablePlane) -> np.ndarray:
    """T_world_tcp (4, 4): R_i = [x_i, y_i, z_i] at ``centre``, moved back along z_i to
    keep the fingertips 4 mm above the table."""
    z = fr.z
    lift = 0.004 - float(plane.height(centre))
    if lift > 0 and abs(float(z @ plane.normal)) > 1e-6:
        centre = centre - z * lift / max(abs(float(z @ plane.normal)), 1e-6)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([fr.x, fr.y, z])  # R_i = [y x z, y, z]
    T[:3, 3] = centre
    return T


def _worst_width(
    fr: _JawFrame, band: np.ndarray, width: float | None, opening_sigma: float
) -> float | None:
    """The widest extent across the jaws with y_i turned about z_i by up to 2 sigma of
    the opening (at most 45 deg), m; None when no width was measured."""
    width_worst = width
    if width is not None:
        turn = min(2.0 * opening_sigma, 45.0)
        x, y = fr.x, fr.y
        for a in np.radians(np.linspace(-turn, turn, 5)):
            xr = np.cos(a) * x + np.sin(a) * y  # R_i rotated by a about z_i
            yr = -np.sin(a) * x + np.cos(a) * y
            w, _ = fr.extent_across(xr, yr, band)
            if w is not None and width_worst is not None:
                width_worst = max(width_worst, w)
    return width_worst


def _jaw_axis(
    scene: Scene, prop: GraspProposal, p: np.ndarray, z: np.ndarray, n: np.ndarray, *, cue: str
) -> np.ndarray:
    """y_i: the opening cue projected perpendicular to z_i, unit; rejects degenerate cues."""
    if isinstance(prop.opening, PixelsOpening):
        try:
            y_raw, _ = _opening_direction(scene, prop.opening.pixels, p, z, cue=f"{cue}.opening")
        except GroundingError as exc:
            raise _Reject(str(exc), p=p, n=n) from None
    else:
        y_raw = n
    if np.linalg.norm(y_raw) < 1e-6:
        raise _Reject(f"{cue}.opening: the two pixels lift to the same point", p=p, n=n)
    y_raw = y_raw / np.linalg.norm(y_raw)
    y = y_raw - z * float(y_raw @ z)  # projected perpendicular to z_i
    angle = float(np.degrees(np.arcsin(min(1.0, float(np.linalg.norm(y))))))
    if angle < MIN_OPENING_ANGLE_DEG:
        raise _Reject(
            f"{cue}.opening: the opening direction is {angle:.0f} deg from the approach axis "
            f"(needs >= {MIN_OPENING_ANGLE_DEG:.0f} deg)",
            p=p,
            n=n,
        )
    return y / np.linalg.norm(y)


def _turn_deg(y: np.ndarray, y2: np.ndarray, z: np.ndarray) -> float:
    """Angle from y to y2 about z [deg], folded into [-90, 90] (jaws are symmetric)."""
    a = float(np.degrees(np.arctan2(float(np.cross(y, y2) @ z), float(y @ y2))))
    if a > 90.0:
        a -= 180.0
    elif a < -90.0:
        a += 180.0
    return a


def _opening_sigma(
    scene: Scene,
    prop: GraspProposal,
    p: np.ndarray,
    z: np.ndarray,
    n: np.ndarray,
    y: np.ndarray,
    n_sigma: float,
    noise: float,
    *,
    cue: str,
) -> tuple[float, float | None]:
    """(1-sigma angle of y_i about z_i [deg], pixel separation of the cue or None)."""
    if not isinstance(prop.opening, PixelsOpening):
        # y_i is n_i projected: its tilt shows in the plane amplified by 1 / sin(n, z)
        sin_nz = float(np.linalg.norm(n - z * float(n @ z)))
        if sin_nz < 1e-3:
            return MAX_SIGMA_DEG, None
        return min(MAX_SIGMA_DEG, n_sigma / sin_nz), None
    px = np.asarray(prop.opening.pixels, dtype=float)
    sep = float(np.linalg.norm(px[1] - px[0]))
    var = 0.0
    lifted_dist: float | None = None
    for k in range(4):
        turns = []
        for sign in (1.0, -1.0):
            q = px.copy()
            q.flat[k] += sign * CUE_NOISE_PX
            try:
                y_k, dist = _opening_direction(scene, q.tolist(), p, z, cue=cue)
            except GroundingError:
                turns.append(sign * MAX_SIGMA_DEG)
                continue
            lifted_dist = dist if dist is not None else lifted_dist
            y_k = y_k - z * float(y_k @ z)
            if np.linalg.norm(y_k) < 1e-6:
                turns.append(sign * MAX_SIGMA_DEG)
                continue
            turns.append(_turn_deg(y, y_k / np.linalg.norm(y_k), z))
        var += (0.5 * (turns[0] - turns[1])) ** 2
    try:
        _, dist0 = _opening_direction(scene, prop.opening.pixels, p, z, cue=cue)
    except GroundingError:
        dist0 = lifted_dist
    if dist0 is not None:
        # the lifted pixels decide: their depth noise over their distance
        var += float(np.degrees(np.arctan2(np.sqrt(2.0) * noise, max(dist0, 1e-6)))) ** 2
    return float(min(MAX_SIGMA_DEG, np.sqrt(var))), sep


def _along_range(
    rel: np.ndarray, x: np.ndarray, y: np.ndarray, band: np.ndarray, width: float | None
) -> list[float]:
    """[lo, hi] slide of the grasp centre along x_i keeping both pads on the object [m].

    ``rel``: object points relative to the grasp centre's (x, y) position.
    """
    if width is None:
        return [0.0, 0.0]
    ay, ax = rel @ y, rel @ x
    sel = band & (np.abs(ay) < 0.5 * width + 0.005) & (np.abs(ax) < MAX_ALONG_M + 0.03)
    if int(sel.sum()) < 10:
        return [0.0, 0.0]
    lo, hi = np.percentile(ax[sel], [2.0, 98.0])
    return [
        float(np.clip(lo + PAD_HALF_M, -MAX_ALONG_M, 0.0)),
        float(np.clip(hi - PAD_HALF_M, 0.0, MAX_ALONG_M)),
    ]


def _uncertainty(
    *,
    opening_sigma: float,
    approach_sigma: float,
    position_sigma: float,
    sep_px: float | None,
    noise: float,
    width: float | None,
    width_worst: float | None,
    along: list[float],
) -> GraspUncertainty:
    why: list[str] = []
    if opening_sigma > ILL_POSED_SIGMA_DEG:
        by = (
            f" (the two cue pixels are {sep_px:.0f} px apart under {CUE_NOISE_PX:.0f} px "
            "pointing noise)"
            if sep_px is not None
            else ""
        )
        why.append(f"opening direction uncertain by {opening_sigma:.0f} deg{by}")
    if approach_sigma > ILL_POSED_SIGMA_DEG:
        why.append(f"approach direction uncertain by {approach_sigma:.0f} deg")
    margin = None if width_worst is None else MAX_WIDTH_M - width_worst
    if margin is not None and margin < 0:
        why.append(
            f"with the opening turned by 2 sigma the object is {width_worst * 1000:.0f} mm "  # type: ignore[operator]
            f"across the jaws, beyond their {MAX_WIDTH_M * 1000:.0f} mm"
        )
    return GraspUncertainty(
        opening_sigma_deg=round(opening_sigma, 3),
        approach_sigma_deg=round(approach_sigma, 3),
        position_sigma_m=round(position_sigma, 5),
        cue_separation_px=None if sep_px is None else round(sep_px, 2),
        depth_noise_m=round(noise, 5),
        width_m=None if width is None else round(width, 4),
        width_worst_m=None if width_worst is None else round(width_worst, 4),
        jaw_margin_m=None if margin is None else round(margin, 4),
        along_m=[round(a, 4) for a in along],
        ill_posed=bool(why),
        why=why,
    )


def _opening_direction(
    scene: Scene,
    pixels: list[list[int]] | list[list[float]],
    p: np.ndarray,
    z: np.ndarray,
    *,
    cue: str,
) -> tuple[np.ndarray, float | None]:
    """The opening direction y_i (perpendicular to z_i) from the two cue pixels.

    The pixels mark the object's extent, so they often sit on its silhouette or just
    off it, where their depth reading is the table behind. So y_i is the direction in
    the jaw plane (through p_i, normal z_i) whose image at p_i runs along the two pixels
    (``uv_1 - uv_0``); it needs no depth at the pixels. When that plane is seen nearly
    edge-on (the images of two in-plane directions within 17 deg of each other), the
    image direction cannot pick y_i and the lifted pixels' difference is used instead.
    Returns (y_i, the lifted pixels' 3D distance [m] when they decided, else None).
    """
    a = check_pixel(scene, pixels[0], cue=f"{cue}.pixels[0]")
    b = check_pixel(scene, pixels[1], cue=f"{cue}.pixels[1]")
    d = b - a
    if np.linalg.norm(d) < 1.0:
        raise GroundingError(cue, "the two opening pixels coincide")
    e1 = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(z, e1)
    uv0 = scene.camera.project_world(p)
    j1 = scene.camera.project_world(p + 0.01 * e1) - uv0  # image of e1 at p_i
    j2 = scene.camera.project_world(p + 0.01 * e2) - uv0
    cross = float(j1[0] * j2[1] - j1[1] * j2[0])
    if abs(cross) < 0.3 * np.linalg.norm(j1) * np.linalg.norm(j2):
        y = lift_pixel(scene, pixels[1], cue=f"{cue}.pixels[1]") - lift_pixel(
            scene, pixels[0], cue=f"{cue}.pixels[0]"
        )
        return y - z * float(y @ z), float(np.linalg.norm(y))
    # J y || d with y = cos(phi) e1 + sin(phi) e2:  cos (j1 x d) + sin (j2 x d) = 0
    c1 = float(j1[0] * d[1] - j1[1] * d[0])
    c2 = float(j2[0] * d[1] - j2[1] * d[0])
    phi = np.arctan2(-c1, c2)
    y = np.cos(phi) * e1 + np.sin(phi) * e2
    if float((np.cos(phi) * j1 + np.sin(phi) * j2) @ d) < 0:  # sign: pixel 0 -> pixel 1
        y = -y
    return y, None


def _snap_to_mask(uv: np.ndarray, mask: np.ndarray, *, cue: str, radius_px: int = 3) -> np.ndarray:
    u, v = (int(c) for c in np.rint(uv))
    if mask[v, u]:
        return uv
    win = mask[max(v - radius_px, 0) : v + radius_px + 1, max(u - radius_px, 0) : u + radius_px + 1]
    vv, uu = np.nonzero(win)
    if vv.size == 0:
        raise _Reject(
            f"{cue}.anchor: pixel [{u}, {v}] is not on the object segment (nor within "
            f"{radius_px} px of it)"
        )
    vv, uu = vv + max(v - radius_px, 0), uu + max(u - radius_px, 0)
    i = int(np.argmin((uu - u) ** 2 + (vv - v) ** 2))
    return np.array([uu[i], vv[i]], dtype=float)


def _local_normal(
    scene: Scene, uv: np.ndarray, mask: np.ndarray, p: np.ndarray, noise: float
) -> tuple[np.ndarray, float]:
    """Normal of the object surface around the anchor, toward the camera, and its tilt
    sigma [deg]."""
    u, v = (int(c) for c in np.rint(uv))
    pts = np.zeros((0, 3))
    for r in (6, 10, 16):
        sl = (slice(max(v - r, 0), v + r + 1), slice(max(u - r, 0), u + r + 1))
        ok = mask[sl] & (scene.depth[sl] > 0)
        pts = world_image(scene)[sl][ok]
        pts = pts[np.linalg.norm(pts - p, axis=1) < 0.03]
        if len(pts) >= 15:
            break
    if len(pts) < 3:
        n = camera_position(scene) - p
        return n / np.linalg.norm(n), UNFITTED_NORMAL_SIGMA_DEG
    fit = fit_plane_ransac(pts, threshold=0.003, iterations=100)
    n = fit.normal
    n = n if float(n @ (camera_position(scene) - p)) > 0 else -n
    face = _face_behind(scene, mask, p, noise)
    if face is not None:
        return face
    return n, _normal_sigma_deg(pts[fit.inliers], noise)


def _normal_sigma_deg(pts: np.ndarray, noise: float) -> float:
    """Tilt sigma of a least-squares plane normal [deg]: atan(s / sqrt(N lambda_min)).

    ``s`` the points' spread about the plane (at least the depth noise), lambda_min the
    smaller in-plane variance of the N points (the slope of a line fit has variance
    s^2 / sum x^2).
    """
    if len(pts) < 3:
        return UNFITTED_NORMAL_SIGMA_DEG
    c = pts - pts.mean(axis=0)
    ev = np.linalg.eigvalsh(c.T @ c / len(pts))  # ascending
    s = max(float(np.sqrt(max(ev[0], 0.0))), noise)
    spread = float(np.sqrt(len(pts) * max(ev[1], 1e-12)))
    return float(min(MAX_SIGMA_DEG, np.degrees(np.arctan2(s, spread))))


def _face_behind(
    scene: Scene, mask: np.ndarray, p: np.ndarray, noise: float
) -> tuple[np.ndarray, float] | None:
    """Normal of the larger face a protruding anchor stands on (a handle on a door) and its
    tilt sigma [deg], or None.

    The dominant plane (RANSAC, 4 mm) of the object points within 5 cm of p_i; when
    p_i lies more than 1 cm in front of it (toward the camera), the anchor is on a
    protrusion and "inward" means into that face, not into the protrusion's own
    curved surface. A convex body never lies in front of its own planes this way.
    """
    pts = world_image(scene)[mask & (scene.depth > 0)]
    pts = pts[np.linalg.norm(pts - p, axis=1) < 0.05]
    if len(pts) < 50:
        return None
    fit = fit_plane_ransac(pts, threshold=0.004, iterations=200, seed=1)
    if fit.inliers.mean() < 0.3:
        return None
    n = fit.normal
    n = n if float(n @ (camera_position(scene) - fit.point)) > 0 else -n
    if float(n @ (p - fit.point)) <= 0.01:
        return None
    return n, _normal_sigma_deg(pts[fit.inliers], noise)


def _extent(values: np.ndarray) -> tuple[float | None, float]:
    """(2-98 percentile spread, its midpoint) of 1D values; (None, 0) if fewer than 10."""
    if values.size < 10:
        return None, 0.0
    lo, hi = np.percentile(values, [2.0, 98.0])
    return float(hi - lo), float(0.5 * (lo + hi))
