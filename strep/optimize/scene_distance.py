"""The scene term's distance: the occupancy's voxel field, made exact near the surface.

The voxel field of :mod:`strep.grounding.occupancy` (rule 4) is lowered by half a voxel
diagonal (8.7 mm at 1 cm) to stay conservative, and trilinear interpolation between voxel
centres adds to that: near a surface it reads 1-2 cm less than the distance to the
grounded points (drawer v2 of Table II: 4.2-4.5 mm where the true clearance is 13-18 mm,
``docs/benchmark.md``). Near the surface this module replaces it by the exact distance to
the occupancy's own points (the depth readings and their occlusion samples, before
voxelisation), lowered by a sensor margin m; far away the voxel field stays:

    e(p)   = |p - x*(p)| - m                        x* the nearest cloud point (cKDTree)
    c(v)   = C * r(v)                               the largest correction allowed
    phi(p) = max(v, min(e, v + c(v)))               v = the voxel field at p

r(v) is 0 for v <= -``inside_m`` (deep in the occupancy: the voxel field's signed
interior, whose gradient points out), rises linearly to 1 at v = 0, stays 1 up to
``near_m`` and falls linearly to 0 at ``far_m``; C is ``cap_voxels`` voxels. So:

- **near the surface** (0 <= v <= ``near_m``, and e - v <= C) phi = e: the exact distance
  to the points minus m (m covers the gap between neighbouring samples: the surface
  between two readings can be nearer than either);
- **far away** (v >= ``far_m``) and deep inside (v <= -``inside_m``) phi = v, bit for bit;
- **never less conservative than the points and the voxel field together**:
  phi <= max(v, e); where the voxel field does not over-estimate (v <= d, d the distance
  to the points) phi <= d. And phi >= v, so a ball the voxel field proves clear of its
  bounds (the scene term's culling, :meth:`SceneOccupancy.lipschitz`) is clear of them here.

phi is continuous (min and max of continuous functions); its gradient is that of the
active piece: (p - x*)/|p - x*| for e, grad v (1 + C r'(v)) for v + c(v), grad v for v.
Frames: world (the occupancy's), metres.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

    from strep.grounding.occupancy import SceneOccupancy


@dataclass(frozen=True)
class NearSurfaceField:
    """phi of the module docstring over ``occupancy`` (the voxel field v) and ``cloud``
    (N, 3) world points, m. ``margin_m`` the sensor margin m, ``near_m`` / ``far_m`` /
    ``inside_m`` the ramp of r(v), ``cap_m`` C, all m."""

    occupancy: SceneOccupancy
    cloud: np.ndarray
    margin_m: float
    near_m: float
    far_m: float
    inside_m: float
    cap_m: float

    @functools.cached_property
    def tree(self) -> cKDTree:
        """The k-d tree of ``cloud``."""
        from scipy.spatial import cKDTree

        return cKDTree(self.cloud)

    @property
    def lipschitz(self) -> float:
        """The voxel field's Lipschitz constant: phi >= v, so a ball it proves clear of a
        bound is clear of it under phi too (used for culling, not as phi's own)."""
        return self.occupancy.lipschitz

    def ramp(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """r(v) (N,) of the module docstring and its derivative dr/dv (N,), 1/m."""
        a, b, w = self.near_m, self.far_m, self.inside_m
        up = np.clip((v + w) / w, 0.0, 1.0)
        down = np.clip((b - v) / (b - a), 0.0, 1.0)
        d_up = np.where((v > -w) & (v < 0.0), 1.0 / w, 0.0)
        d_down = np.where((v > a) & (v < b), -1.0 / (b - a), 0.0)
        return up * down, d_up * down + up * d_down

    def _ramped(
        self, v: np.ndarray, upto: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The points ``near`` (M,) where r(v) > 0 (and v < ``upto``, when given) of the
        voxel field values ``v`` (N,) m, with r and dr/dv there (M,): :meth:`ramp`
        evaluated only where it can be positive (-inside_m < v < far_m; r is 0 elsewhere),
        each value the same, bit for bit, as :meth:`ramp` of all of ``v``."""
        maybe = (v > -self.inside_m) & (v < self.far_m)
        if upto is not None:
            maybe &= v < np.broadcast_to(np.asarray(upto, dtype=float), v.shape)
        cand = np.nonzero(maybe)[0]
        r, dr = self.ramp(v[cand])
        keep = r > 0.0
        return cand[keep], r[keep], dr[keep]

    def distance(
        self, p: np.ndarray, *, gradient: bool = True, upto: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """phi (N,) m and its gradient (N, 3) at world points ``p`` (N, 3) (zeros when
        ``gradient`` is False), the same call as :meth:`SceneOccupancy.distance`.

        ``upto`` (N,) m: where the voxel field already reads ``upto`` or more, return it
        instead of phi (phi >= v, so both are then at least ``upto``: a caller that only
        compares phi with ``upto``, the term's hinge, gets the same answer without the
        k-d tree look-up)."""
        p = np.asarray(p, dtype=float).reshape(-1, 3)
        v, gv = self.occupancy.distance(p, gradient=gradient)
        near, r_near, dr_near = self._ramped(v, upto)
        if near.size == 0 or self.cloud.shape[0] == 0:
            return v, gv
        d, g = v.copy(), gv.copy()
        vn = v[near]
        cap = vn + self.cap_m * r_near  # v + c(v)
        # e is only used below v + c(v): points farther than that + m need no exact answer
        bound = float(np.max(cap)) + self.margin_m + 1e-9
        dist, idx = self.tree.query(p[near], distance_upper_bound=bound)
        e = np.where(np.isfinite(dist), dist - self.margin_m, np.inf)
        low = np.minimum(e, cap)
        take_e = (e <= cap) & (e > vn)
        take_cap = (cap < e) & (cap > vn)
        d[near] = np.maximum(vn, low)
        if gradient:
            gn = gv[near]
            ge = np.zeros_like(gn)
            found = np.nonzero(take_e)[0]
            if found.size:
                diff = p[near[found]] - self.cloud[idx[found]]
                n = np.linalg.norm(diff, axis=1, keepdims=True)
                ge[found] = np.divide(diff, n, out=np.zeros_like(diff), where=n > 0)
            gc = gn * (1.0 + self.cap_m * dr_near)[:, None]
            g[near] = np.where(take_e[:, None], ge, np.where(take_cap[:, None], gc, gn))
        return d, g


_FIELDS: dict[int, tuple[SceneOccupancy, float, NearSurfaceField]] = {}


def near_surface_field(
    occupancy: SceneOccupancy,
    *,
    margin_m: float,
    near_m: float = 0.12,
    far_m: float = 0.22,
    inside_voxels: float = 1.0,
    cap_voxels: float = 3.5,
) -> NearSurfaceField:
    """The :class:`NearSurfaceField` of ``occupancy`` (its ``cloud``; the k-d tree built
    once per occupancy and process: about 0.35 s for drawer v2's 330 000 points).
    ``margin_m`` the sensor margin m, ``near_m`` / ``far_m`` m; ``inside_voxels`` and
    ``cap_voxels`` in the occupancy's voxels."""
    key = id(occupancy)
    hit = _FIELDS.get(key)
    if hit is not None and hit[0] is occupancy and hit[1] == margin_m:
        return hit[2]
    cloud = np.asarray(occupancy.cloud, dtype=float).reshape(-1, 3)
    cloud = cloud[np.all(np.isfinite(cloud), axis=1)]
    v = occupancy.voxel_m
    field = NearSurfaceField(
        occupancy=occupancy,
        cloud=cloud,
        margin_m=float(margin_m),
        near_m=float(near_m),
        far_m=float(far_m),
        inside_m=float(inside_voxels) * v,
        cap_m=float(cap_voxels) * v,
    )
    field.tree  # noqa: B018 -- built here, before any candidate worker forks
    if len(_FIELDS) > 8:
        _FIELDS.clear()
    _FIELDS[key] = (occupancy, margin_m, field)
    return field
