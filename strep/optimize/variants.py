"""Reachable variants of a grasp within its own uncertainty (IK-only screening).

A grasp proposal fixes a TCP pose only as well as its cues do (``GraspUncertainty``,
strep/grounding/grasps.py). When the nominal pose has no IK solution, or only one with
a joint within ``JOINT_MARGIN_RAD`` of its limit, the poses the cues cannot tell apart
from it are tried instead, in the TCP frame (x along the gripped part, y the jaws'
opening, z the approach), pivoting about the grasp centre:

* approach tilt about x and about y, up to 2 sigma of the approach direction (at most
  ``MAX_TILT_DEG``);
* roll about z, up to 2 sigma of the opening direction (at most ``MAX_ROLL_DEG``);
* a slide along x within ``along_m`` (both pads stay on the gripped part).

The offsets form a grid of {-1, -1/2, 0, 1/2, 1} times each bound, ordered by their
normalised size (the closest to the nominal first), preceded by the offset that points
toward the closest pose the nominal IK reached (projected onto the four freedoms and
clipped to the bounds). At most ``MAX_VARIANTS`` are screened by a short IK from two
seeds; the first reachable with joint margin wins and is confirmed by the full
multi-start IK. No trajectory is optimized here: that is the caller's, for the one
variant found.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from strep.optimize.ik import IkResult, continue_ik, default_seeds, solve_ik
from strep.optimize.robot import RobotModel, tcp_pose
from strep.skill.models import GraspUncertainty

#: A joint closer than this to its limit leaves no margin [rad] (about 3 deg).
JOINT_MARGIN_RAD = 0.05
#: Bounds of the search [deg]: tilt of the approach, roll about it.
MAX_TILT_DEG = 20.0
MAX_ROLL_DEG = 30.0
#: Variants screened by IK at most, per candidate.
MAX_VARIANTS = 32
#: Gauss-Newton steps of one screening IK (the full IK takes up to 200 from 4 seeds).
SCREEN_ITERS = 60

_LEVELS = (-1.0, -0.5, 0.0, 0.5, 1.0)


@dataclass(frozen=True)
class Offset:
    """A variant in the TCP frame: tilts about x, y and roll about z [deg], slide along x [m]."""

    tilt_x_deg: float = 0.0
    tilt_y_deg: float = 0.0
    roll_deg: float = 0.0
    along_m: float = 0.0

    def apply(self, T_world_tcp: np.ndarray) -> np.ndarray:
        """The varied pose: slide along the TCP x, then rotate about the (slid) centre."""
        D = np.eye(4)
        D[:3, :3] = Rotation.from_euler(
            "xyz", [self.tilt_x_deg, self.tilt_y_deg, self.roll_deg], degrees=True
        ).as_matrix()
        D[0, 3] = self.along_m
        return np.asarray(T_world_tcp, float) @ D

    def describe(self) -> str:
        parts = []
        if abs(self.tilt_x_deg) > 1e-9 or abs(self.tilt_y_deg) > 1e-9:
            parts.append(f"approach tilted {self.tilt_x_deg:+.1f}/{self.tilt_y_deg:+.1f} deg (x/y)")
        if abs(self.roll_deg) > 1e-9:
            parts.append(f"rolled {self.roll_deg:+.1f} deg")
        if abs(self.along_m) > 1e-9:
            parts.append(f"slid {self.along_m * 1000:+.0f} mm along the part")
        return ", ".join(parts) if parts else "nominal"

    def as_dict(self) -> dict[str, float]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class Bounds:
    """Half-widths of the search: tilt, roll [deg]; slide range [lo, hi] along x [m]."""

    tilt_deg: float
    roll_deg: float
    along_lo_m: float
    along_hi_m: float

    @classmethod
    def of(cls, unc: GraspUncertainty | None) -> Bounds:
        if unc is None:
            return cls(0.0, 0.0, 0.0, 0.0)
        return cls(
            min(2.0 * unc.approach_sigma_deg, MAX_TILT_DEG),
            min(2.0 * unc.opening_sigma_deg, MAX_ROLL_DEG),
            min(0.0, float(unc.along_m[0])),
            max(0.0, float(unc.along_m[1])),
        )

    @property
    def empty(self) -> bool:
        return self.tilt_deg <= 0 and self.roll_deg <= 0 and self.along_hi_m - self.along_lo_m <= 0

    def describe(self) -> str:
        return (
            f"tilt +-{self.tilt_deg:.1f} deg, roll +-{self.roll_deg:.1f} deg, slide "
            f"{self.along_lo_m * 1000:+.0f}..{self.along_hi_m * 1000:+.0f} mm"
        )

    def clip(self, o: Offset) -> Offset:
        t, r = self.tilt_deg, self.roll_deg
        return Offset(
            float(np.clip(o.tilt_x_deg, -t, t)),
            float(np.clip(o.tilt_y_deg, -t, t)),
            float(np.clip(o.roll_deg, -r, r)),
            float(np.clip(o.along_m, self.along_lo_m, self.along_hi_m)),
        )


@dataclass(frozen=True)
class Reach:
    """IK screening of one pose: ``ik`` the best solve, ``margin_rad`` its smallest
    distance to a joint limit (negative never; 0 at a limit)."""

    ik: IkResult
    margin_rad: float

    @property
    def reachable(self) -> bool:
        return bool(self.ik.success)

    @property
    def with_margin(self) -> bool:
        return self.reachable and self.margin_rad >= JOINT_MARGIN_RAD


@dataclass(frozen=True)
class VariantSearch:
    """Outcome for one candidate: the pose to optimize (``pose``, with ``q`` its IK
    solution) or ``pose`` None with ``reason``; ``offset`` None for the nominal pose."""

    pose: np.ndarray | None
    q: np.ndarray | None
    offset: Offset | None
    nominal: Reach
    screened: int
    bounds: Bounds
    reason: str | None = None
    notes: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {
            "offset": None if self.offset is None else self.offset.as_dict(),
            "description": None if self.offset is None else self.offset.describe(),
            "screened": self.screened,
            "bounds": self.bounds.describe(),
            "nominal_reachable": self.nominal.reachable,
            "nominal_joint_margin_rad": round(self.nominal.margin_rad, 4),
            "nominal_ik_error_mm": round(self.nominal.ik.position_error_m * 1000, 2),
            "nominal_ik_error_deg": round(float(np.degrees(self.nominal.ik.rotation_error_rad)), 2),
        }


def joint_margin(panda: RobotModel, q: np.ndarray) -> float:
    """Smallest distance of ``q`` (nj,) to a joint limit [rad]."""
    return float(min(np.min(q - panda.q_lower), np.min(panda.q_upper - q)))


def reach(
    panda: RobotModel,
    T_world_tcp: np.ndarray,
    seeds: list[np.ndarray] | None = None,
    *,
    max_iters: int = 200,
    solves: list[tuple[np.ndarray, IkResult]] | None = None,
    earlier: list[tuple[np.ndarray, IkResult]] | None = None,
) -> Reach:
    """IK from each seed in turn; the first solution with joint margin, else the solution
    with the largest margin, else the closest miss. ``solves``: each (seed, solve) is
    appended to it. ``earlier``: (seed, solve) of this pose with a lower step cap (another
    call's ``solves``); a seed among them is continued from where its solve stopped
    (:func:`strep.optimize.ik.continue_ik`: the same result)."""
    seeds = seeds if seeds is not None else default_seeds(panda)
    d = panda.new_data()
    best_ok: Reach | None = None
    best_miss: IkResult | None = None
    for seed in seeds:
        key = np.asarray(seed, float).tobytes()
        before = next((r for s, r in earlier or [] if s.tobytes() == key), None)
        if before is not None:
            r = continue_ik(panda, T_world_tcp, before, max_iters=max_iters, data=d)
        else:
            r = solve_ik(panda, T_world_tcp, seed, max_iters=max_iters, data=d)
        if solves is not None:
            solves.append((seed, r))
        if r.success:
            m = joint_margin(panda, r.q)
            cand = Reach(r, m)
            if cand.with_margin:
                return cand
            if best_ok is None or m > best_ok.margin_rad:
                best_ok = cand
        elif best_miss is None or (
            r.position_error_m + 0.1 * r.rotation_error_rad
            < best_miss.position_error_m + 0.1 * best_miss.rotation_error_rad
        ):
            best_miss = r
    if best_ok is not None:
        return best_ok
    assert best_miss is not None
    return Reach(best_miss, joint_margin(panda, best_miss.q))


def offsets(
    bounds: Bounds, toward: Offset | None = None, limit: int = MAX_VARIANTS
) -> list[Offset]:
    """The variants to screen, closest first (``toward`` first when given), at most ``limit``."""
    dims: list[list[float]] = []
    for b in (bounds.tilt_deg, bounds.tilt_deg, bounds.roll_deg):
        dims.append([0.0] if b <= 0 else [lv * b for lv in _LEVELS])
    dims.append(
        sorted(
            {0.0}
            | {lv * bounds.along_hi_m for lv in _LEVELS if lv > 0}
            | {-lv * bounds.along_lo_m for lv in _LEVELS if lv < 0}
        )
    )
    scale = [
        max(bounds.tilt_deg, 1e-9),
        max(bounds.tilt_deg, 1e-9),
        max(bounds.roll_deg, 1e-9),
        max(bounds.along_hi_m - bounds.along_lo_m, 1e-9) / 2,
    ]
    grid = [c for c in itertools.product(*dims) if any(abs(v) > 0 for v in c)]
    grid.sort(key=lambda c: (float(np.sum((np.asarray(c) / scale) ** 2)), c))
    out: list[Offset] = []
    if toward is not None:
        t = bounds.clip(toward)
        if any(abs(v) > 1e-9 for v in t.__dict__.values()):
            out.append(t)
    out += [Offset(*c) for c in grid]
    return out[:limit]


def toward_reached(T_nominal: np.ndarray, T_reached: np.ndarray) -> Offset:
    """The offset (in the four freedoms) from the nominal pose toward the pose IK reached."""
    D = np.linalg.inv(T_nominal) @ T_reached
    rx, ry, rz = Rotation.from_matrix(D[:3, :3]).as_euler("xyz", degrees=True)
    return Offset(float(rx), float(ry), float(rz), float(D[0, 3]))


def search_variant(
    panda: RobotModel,
    T_world_tcp: np.ndarray,
    uncertainty: GraspUncertainty | None,
    *,
    limit: int = MAX_VARIANTS,
) -> VariantSearch:
    """The pose to optimize for one candidate: the nominal when it is reachable with joint
    margin, else the closest variant within its uncertainty that is, else a reachable
    nominal without margin; ``pose`` None (with the reason) when nothing is reachable."""
    T = np.asarray(T_world_tcp, float)
    nominal = reach(panda, T)
    bounds = Bounds.of(uncertainty)
    if nominal.with_margin:
        return VariantSearch(T, nominal.ik.q, None, nominal, 0, bounds)
    toward = None
    if not nominal.reachable:
        toward = toward_reached(T, tcp_pose(panda, nominal.ik.q))
    cands = [] if bounds.empty else offsets(bounds, toward, limit)
    seeds = [nominal.ik.q, panda.q_ready.copy()]
    fallback: tuple[Offset, Reach] | None = None
    for k, off in enumerate(cands):
        Tv = off.apply(T)
        screened: list[tuple[np.ndarray, IkResult]] = []
        screen = reach(panda, Tv, seeds, max_iters=SCREEN_ITERS, solves=screened)
        if not screen.reachable:
            continue
        full = (
            screen
            if screen.with_margin
            else reach(panda, Tv, [screen.ik.q, *default_seeds(panda)], earlier=screened)
        )
        if full.with_margin:
            return VariantSearch(Tv, full.ik.q, off, nominal, k + 1, bounds)
        if fallback is None and full.reachable:
            fallback = (off, full)
    n = len(cands)
    if nominal.reachable:
        note = (
            f"grasp reachable only {nominal.margin_rad:.3f} rad from a joint limit; none of "
            f"{n} variants within its uncertainty ({bounds.describe()}) leaves "
            f"{JOINT_MARGIN_RAD} rad"
        )
        return VariantSearch(T, nominal.ik.q, None, nominal, n, bounds, notes=[note])
    if fallback is not None:
        off, full = fallback
        note = f"variant without joint margin ({full.margin_rad:.3f} rad)"
        return VariantSearch(off.apply(T), full.ik.q, off, nominal, n, bounds, notes=[note])
    ik = nominal.ik
    reason = (
        f"grasp: pose unreachable by IK (closest {ik.position_error_m * 1000:.1f} mm / "
        f"{np.degrees(ik.rotation_error_rad):.1f} deg away, at "
        f"[{', '.join(f'{x:.3f}' for x in T[:3, 3])}] m)"
    )
    if bounds.empty:
        reason += "; its cues leave no freedom to vary it"
    else:
        reason += (
            f"; none of {n} variants within its uncertainty ({bounds.describe()}) is reachable"
        )
    return VariantSearch(None, None, None, nominal, n, bounds, reason=reason)
