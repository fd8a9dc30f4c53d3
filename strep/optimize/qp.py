"""One SQP step as a sparse QP: assembly (``build_qp``) separate from solving (``solve_qp``).

Decision variable: the step ``dq`` of the whole joint trajectory, ``x = vec(dQ)`` knot
major (``x[nj t + j]`` = joint j at knot t), n = nj T (nj arm joints, 7 on the
Panda). The QP is OSQP's form

    minimise 1/2 x^T P x + q^T x   subject to   l <= A x <= u

with ``P = 2 sum_terms J^T W J + mu I`` (Gauss-Newton on the cost terms, exact for the
linear ones such as smoothness and acceleration, and Levenberg-Marquardt damping ``mu``)
and ``q = 2 sum J^T W r``, summed over whatever terms the SQP passes
(:mod:`strep.optimize.protocol`; none is known here by name). A residual row block of
width w couples knots t..t+w-1 and fills the blocks (t+a, t+b) of P.
Rows of A: the identity (joint bounds intersected with the trust-region box), the
consecutive-knot differences (velocity limits), then the rows of constraint terms (the
grasp at knot 0), in the order of :class:`QpPattern`'s constraint blocks.

The sparsity pattern of P (nj x nj blocks on the diagonal and ``band`` block
off-diagonals: 2 for the default terms, whose rows couple at most knots t, t+1, t+2; 3
with the jerk term) and of A is fixed by :class:`QpPattern` once per knot count, so
successive iterations and grasp candidates only update values
(``OSQP.update(Px=..., Ax=...)``), never re-setup.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse import _sparsetools  # the kernels behind a CSR/CSC matrix's ``@``

from strep.optimize.protocol import ConstraintRows, Residual

#: Arm joints of the default robot (the Panda); patterns and blocks take ``n_joints``.
NJ = 7

#: Rows of a constraint term in A (the protocol's :class:`ConstraintRows`).
ConstraintBlock = ConstraintRows


@dataclass
class QpPattern:
    """Fixed sparsity of P (upper triangle, CSC) and A for T knots, with value maps.

    ``P_perm`` maps the canonical value vector ``[upper(H0_t) for t, H1_t for t, ...,
    H{band}_t for t]`` (``Hd_t`` the block coupling knots t and t+d) to ``P.data``;
    ``A_perm`` does the same for the constraint-term rows of A.
    """

    n_knots: int
    constraint_blocks: tuple[ConstraintBlock, ...]
    n_joints: int = NJ
    band: int = 2
    P_template: sp.csc_matrix = field(init=False)
    P_perm: np.ndarray = field(init=False)
    A_template: sp.csc_matrix = field(init=False)
    A_perm: np.ndarray = field(init=False)
    A_const_data: np.ndarray = field(init=False)
    n_bound_rows: int = field(init=False)
    n_velocity_rows: int = field(init=False)
    row_offset: dict[str, int] = field(init=False)

    def __post_init__(self) -> None:
        T, nj = self.n_knots, self.n_joints
        iu, ju = np.triu_indices(nj)
        rows, cols = [], []
        t = np.arange(T)
        rows.append((nj * t[:, None] + iu[None]).ravel())
        cols.append((nj * t[:, None] + ju[None]).ravel())
        ii, jj = np.meshgrid(np.arange(nj), np.arange(nj), indexing="ij")
        for off in range(1, self.band + 1):
            tt = np.arange(max(T - off, 0))
            rows.append((nj * tt[:, None] + ii.ravel()[None]).ravel())
            cols.append((nj * (tt[:, None] + off) + jj.ravel()[None]).ravel())
        r, c = np.concatenate(rows), np.concatenate(cols)
        n = nj * T
        coo = sp.coo_matrix((np.arange(1, r.size + 1, dtype=float), (r, c)), shape=(n, n))
        P = coo.tocsc()
        P.sort_indices()
        self.P_perm = (P.data - 1).astype(np.int64)
        # the same map from the blocks' flat values [H0.ravel(), H1.ravel(), ...]
        ntri, T0 = iu.size, T * nj * nj
        canon_flat = np.arange(r.size)
        canon_flat[: T * ntri] = (nj * nj * t[:, None] + nj * iu[None] + ju[None]).ravel()
        canon_flat[T * ntri :] = T0 + np.arange(r.size - T * ntri)
        self._P_from_flat = canon_flat[self.P_perm]
        P.data = np.zeros_like(P.data)
        self.P_template = P
        # banded (upper) storage of P for the direct equality-QP path
        coo_p = P.tocoo()
        self.bandwidth = int(np.max(coo_p.col - coo_p.row)) if coo_p.nnz else 0
        csc_rows = P.indices
        csc_cols = np.repeat(np.arange(n), np.diff(P.indptr))
        self._band_index = (self.bandwidth + csc_rows - csc_cols, csc_cols)

        # A: identity, velocity differences, constraint-term rows
        n_vel = nj * max(T - 1, 0)
        self.n_bound_rows, self.n_velocity_rows = n, n_vel
        a_rows = [np.arange(n)]
        a_cols = [np.arange(n)]
        a_vals = [np.ones(n)]
        k = np.arange(n_vel)
        a_rows += [n + k, n + k]
        a_cols += [k, k + nj]
        a_vals += [-np.ones(n_vel), np.ones(n_vel)]
        n_const = a_rows[0].size + 2 * n_vel
        offset = n + n_vel
        self.row_offset = {}
        for blk in self.constraint_blocks:
            self.row_offset[blk.name] = offset
            wn = blk.width * nj
            for kk, knot in enumerate(blk.knots):
                rr = offset + kk * blk.m + np.repeat(np.arange(blk.m), wn)
                cc = nj * knot + np.tile(np.arange(wn), blk.m)
                a_rows.append(rr)
                a_cols.append(cc)
                a_vals.append(np.zeros(rr.size))
            offset += blk.m * len(blk.knots)
        ar, ac = np.concatenate(a_rows), np.concatenate(a_cols)
        tag = np.arange(1, ar.size + 1, dtype=float)
        A = sp.coo_matrix((tag, (ar, ac)), shape=(offset, n)).tocsc()
        A.sort_indices()
        order = (A.data - 1).astype(np.int64)  # canonical index of each CSC entry
        values = np.concatenate(a_vals)
        self.A_const_data = values[order]
        is_term = order >= n_const
        self.A_perm = np.nonzero(is_term)[0]  # CSC positions of the term rows ...
        self._A_term_canon = order[is_term] - n_const  # ... and their canonical index
        A.data = self.A_const_data.copy()
        self.A_template = A
        self._term_rows_csr(A, n + n_vel)
        for M in (self.P_template, self.A_template):  # shared by every QP's P and A
            M.indices.flags.writeable = False
            M.indptr.flags.writeable = False

    def _term_rows_csr(self, A: sp.csc_matrix, first: int) -> None:
        """The CSR layout of A's constraint-term rows (``first`` on): ``A.tocsr()``'s
        index arrays of those rows and the CSC positions of their values, in its order."""
        tagged = A.copy()
        tagged.data = np.arange(1, A.nnz + 1, dtype=float)
        rows = tagged.tocsr()[first:]
        self._term_first = first
        self._term_from_csc = (rows.data - 1).astype(np.int64)
        self._A_const_pos = np.setdiff1d(np.arange(A.nnz), self.A_perm)
        rows.data = np.zeros(rows.nnz)
        rows.indices.flags.writeable = False  # shared by every QP's term rows
        rows.indptr.flags.writeable = False
        self._term_template = rows

    def term_rows(self, A: sp.csc_matrix) -> sp.csr_matrix | None:
        """The constraint-term rows of ``A`` (CSR, as ``A.tocsr()[first:]`` gives them), or
        None when A is not this pattern's: another sparsity or other identity and
        velocity rows (then the caller takes the general path)."""
        tmpl = self.A_template
        if (
            A.shape != tmpl.shape
            or A.nnz != tmpl.nnz
            or not (A.indptr is tmpl.indptr or np.array_equal(A.indptr, tmpl.indptr))
            or not (A.indices is tmpl.indices or np.array_equal(A.indices, tmpl.indices))
        ):
            return None
        const = self._A_const_pos
        if not np.array_equal(A.data[const], self.A_const_data[const]):
            return None
        return _with_data(self._term_template, A.data[self._term_from_csc])

    @property
    def n_vars(self) -> int:
        return self.n_joints * self.n_knots

    @property
    def n_rows(self) -> int:
        return int(self.A_template.shape[0])

    def P_banded(self, P_data: np.ndarray) -> np.ndarray:
        """P (given by its CSC data) in LAPACK upper banded storage (bandwidth+1, n)."""
        ab = np.zeros((self.bandwidth + 1, self.n_vars))
        ab[self._band_index] = P_data
        return ab

    def P_data(self, H: Sequence[np.ndarray]) -> np.ndarray:
        """P.data from block arrays ``H[d]`` (T-d, nj, nj), d = 0..band (H[0] symmetric)."""
        if len(H) != self.band + 1:
            raise ValueError(f"P_data: {len(H)} block diagonals for band {self.band}")
        T, nj = self.n_knots, self.n_joints
        for d, h in enumerate(H):
            if h.shape != (max(T - d, 0), nj, nj):
                raise ValueError(f"P_data: block diagonal {d} has shape {h.shape}")
        return np.concatenate([h.ravel() for h in H])[self._P_from_flat]

    def A_data(self, term_rows: np.ndarray) -> np.ndarray:
        """A.data with the constraint-term Jacobian values (canonical row-major order)."""
        data = self.A_const_data.copy()
        data[self.A_perm] = term_rows[self._A_term_canon]
        return data


def _with_data(template: Any, data: np.ndarray) -> Any:
    """``copy.copy(template)`` (a scipy sparse matrix: same class, shape and index arrays,
    shared) holding ``data``, without re-checking the format as a constructor would."""
    out = template.__class__.__new__(template.__class__)
    out.__dict__.update(template.__dict__)
    out.data = data
    return out


@dataclass(frozen=True)
class QpProblem:
    """One SQP step: minimise 1/2 x'Px + q'x s.t. l <= Ax <= u (P upper-triangular CSC).

    ``meta``: knot count, term costs at the linearisation point, damping, row layout.
    """

    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    l: np.ndarray
    u: np.ndarray
    meta: dict[str, Any]

    def dump(self, path: str) -> None:
        """Write the problem to an ``.npz`` for inspection (P, A as CSC triplets)."""
        np.savez(
            path,
            P_data=self.P.data,
            P_indices=self.P.indices,
            P_indptr=self.P.indptr,
            P_shape=self.P.shape,
            q=self.q,
            A_data=self.A.data,
            A_indices=self.A.indices,
            A_indptr=self.A.indptr,
            A_shape=self.A.shape,
            l=self.l,
            u=self.u,
        )

    def objective(self, x: np.ndarray) -> float:
        """1/2 x'Px + q'x with P given as its upper triangle: ``P x + P' x - diag(P) x``."""
        P = self.P
        n = P.shape[0]
        if not (
            x.__class__ is np.ndarray
            and x.dtype == np.float64
            and x.shape == (n,)
            and x.flags.c_contiguous
            and P.format == "csc"
            and P.dtype == np.float64
            and P.shape == (n, n)
        ):
            Px = P @ x + P.T @ x - P.diagonal() * x
            return float(0.5 * x @ Px + self.q @ x)
        # the kernels that P @ x, P.T @ x and P.diagonal() call, without building P.T
        Pu, Pl, d = np.zeros(n), np.zeros(n), np.empty(n)
        _sparsetools.csc_matvec(n, n, P.indptr, P.indices, P.data, x, Pu)
        _sparsetools.csr_matvec(n, n, P.indptr, P.indices, P.data, x, Pl)
        _sparsetools.csr_diagonal(0, n, n, P.indptr, P.indices, P.data, d)
        Px = Pu + Pl - d * x
        return float(0.5 * x @ Px + self.q @ x)


def _add_rows(out: np.ndarray, knots: np.ndarray, values: np.ndarray, layout: str) -> None:
    """out[knots] += values; ``layout`` from :func:`_knot_layout`."""
    if layout == "consecutive":
        out[knots[0] : knots[0] + knots.shape[0]] += values
    elif layout == "unique":
        out[knots] += values
    else:
        np.add.at(out, knots, values)


def _knot_layout(knots: np.ndarray) -> str:
    """ "consecutive" (a slice), "unique" (fancy index) or "repeated" (np.add.at)."""
    n = knots.shape[0]
    if n < 2:
        return "consecutive" if n else "unique"
    if (knots[1:] > knots[:-1]).all():  # strictly increasing: no knot twice
        # integers: consecutive exactly when they span n - 1
        return "consecutive" if knots[-1] - knots[0] == n - 1 else "unique"
    return "unique" if np.unique(knots).size == n else "repeated"


#: ``(J, weight, (WJ)', (WJ)'J)`` of the last few constant Jacobians, by ``id(J)``
_GN_CACHE: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
_GN_CACHE_SIZE = 8


def _gauss_newton_products(J: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(W J)'`` (n, k, m), a transposed view, and ``(W J)' J`` (n, k, k) of a cost
    residual's rows (J (n, m, k), weight (n, m)). For a read-only J that owns its memory
    (a linear term's constant Jacobian, :class:`strep.optimize.linear_terms.FiniteDifferenceCost`)
    they are kept, and given again while the same J comes with the same weight bytes:
    the same values as computing them anew."""
    const = not J.flags.writeable and J.base is None
    if const:
        hit = _GN_CACHE.get(id(J))
        if (
            hit is not None
            and hit[0] is J
            and hit[1].shape == weight.shape
            and hit[1].dtype == weight.dtype
            and hit[1].tobytes() == weight.tobytes()
        ):
            return hit[2], hit[3]
    WJt = (weight[:, :, None] * J).transpose(0, 2, 1)
    h = WJt @ J
    if const:
        while len(_GN_CACHE) >= _GN_CACHE_SIZE:
            _GN_CACHE.pop(next(iter(_GN_CACHE)))
        WJt.flags.writeable = h.flags.writeable = False
        _GN_CACHE[id(J)] = (J, weight.copy(), WJt, h)
    return WJt, h


def accumulate_banded(
    residuals: Sequence[Residual], n_knots: int, n_joints: int = NJ, band: int = 2
) -> tuple[list[np.ndarray], np.ndarray, list[Residual]]:
    """Gauss-Newton blocks of the cost residuals, any width up to ``band + 1``.

    Returns (H, g, constraint residuals): ``H[d]`` (T-d, nj, nj) the block coupling knots
    t and t+d of ``sum J'WJ``; ``g`` (T, nj) = ``sum J'Wr``.
    """
    H = [np.zeros((max(n_knots - d, 0), n_joints, n_joints)) for d in range(band + 1)]
    g = np.zeros((n_knots, n_joints))
    constraints = []
    nj = n_joints
    for res in residuals:
        if res.kind == "constraint":
            constraints.append(res)
            continue
        if res.r.shape[0] == 0:
            continue
        assert res.J is not None
        w = res.width
        if w - 1 > band:
            raise ValueError(
                f"term {res.name!r} couples {w} knots; the QP pattern allows {band + 1}"
            )
        WJt, h = _gauss_newton_products(res.J, res.weight)
        gg = (WJt @ res.r[:, :, None])[:, :, 0]
        knots = res.knots
        layout = _knot_layout(knots)
        if w == 1:
            _add_rows(H[0], knots, h, layout)
            _add_rows(g, knots, gg, layout)
            continue
        h5 = h.reshape(-1, w, nj, w, nj)
        g3 = gg.reshape(-1, w, nj)
        for a in range(w):
            _add_rows(g, knots + a, g3[:, a], layout)
            for b in range(a, w):
                _add_rows(H[b - a], knots + a, h5[:, a, :, b, :], layout)
    return H, g, constraints


def accumulate_residuals(
    residuals: Sequence[Residual], n_knots: int, n_joints: int = NJ
) -> tuple[np.ndarray, np.ndarray, list[Residual]]:
    """The block-diagonal part from the per-knot (width 1) cost residuals: H0 (T,nj,nj) =
    sum J'WJ, g (T,nj) = sum J'Wr, and the constraint residuals (for a per-knot
    Gauss-Newton projection; banded terms are left out)."""
    per_knot = [r for r in residuals if r.width == 1]
    H, g, cons = accumulate_banded(per_knot, n_knots, n_joints, band=0)
    cons += [r for r in residuals if r.width != 1 and r.kind == "constraint"]
    return H[0], g, cons


#: Constraint blocks named ``<hinge term><NEAR_SUFFIX>`` hold near-contact rows.
NEAR_SUFFIX = ":near"
#: The bound of an unused near-contact slot (0 dq <= UNUSED_SLOT): OSQP's infinity, but
#: finite, so a warm start that holds the slot gives a finite multiplier (0 * inf = NaN).
UNUSED_SLOT = 1e30


def near_contact_rows(
    residuals: Sequence[Residual], blk: ConstraintBlock, n_knots: int, n_joints: int
) -> tuple[np.ndarray, np.ndarray]:
    """The QP rows of block ``blk`` (``m`` slots at every knot) from the near-contact rows
    of its hinge term (:func:`strep.optimize.terms.hinge_residual`: weight 0, finite
    ``upper``): per knot the ``m`` closest to their bound (largest r), each
    ``J dq_t <= upper - r``; unused slots are ``0 dq <= UNUSED_SLOT``. Returns J (T, m, nj)
    and the upper bounds (T m,); the lower bounds are -UNUSED_SLOT. A hinge term with no residual
    (no occupancy, say) leaves every slot unused."""
    name = blk.name[: -len(NEAR_SUFFIX)]
    J = np.zeros((n_knots, blk.m, n_joints))
    u = np.full((n_knots, blk.m), UNUSED_SLOT)
    res = next((r for r in residuals if r.name == name), None)
    if res is None or res.upper is None or res.J is None or not res.r.shape[0]:
        return J, u.ravel()
    rows = np.nonzero(np.isfinite(res.upper[:, 0]))[0]
    t, r = res.knots[rows], res.r[rows, 0]
    order = np.lexsort((-r, t))  # by knot, then the closest first
    rows, t = rows[order], t[order]
    first = np.searchsorted(t, t, side="left")
    rank = np.arange(t.size) - first
    keep = rank < blk.m
    rows, t, rank = rows[keep], t[keep], rank[keep]
    J[t, rank] = res.J[rows, 0]
    u[t, rank] = res.upper[rows, 0] - res.r[rows, 0]
    return J, u.ravel()


def build_qp(
    pattern: QpPattern,
    residuals: Sequence[Residual],
    Q: np.ndarray,
    *,
    q_lower: np.ndarray,
    q_upper: np.ndarray,
    dq_velocity_max: np.ndarray,
    damping: float,
    max_step: float,
) -> QpProblem:
    """Assemble the QP of one SQP step at trajectory ``Q`` (T, nj) from the terms'
    ``residuals`` (costs and constraints alike).

    ``dq_velocity_max`` (T-1, nj): hard bound on ``|q_{t+1} - q_t|``. Joint bounds
    ``q_lower``/``q_upper`` [rad]: (nj,), or (T, nj) per knot (``sqp.contact_box``'s
    tighter box at knots near a new contact). A block ``"<hinge>:near"`` of the pattern holds the
    near-contact rows of that hinge term (:func:`near_contact_rows`).
    """
    T, nj = Q.shape
    H, g, cons = accumulate_banded(residuals, T, nj, band=pattern.band)
    eye = np.eye(nj)
    blocks = [2.0 * H[0] + damping * eye, *(2.0 * h for h in H[1:])]
    P = _with_data(pattern.P_template, pattern.P_data(blocks))  # the pattern's index arrays
    grad = 2.0 * g
    # rows: bounds & trust region, velocity, constraint terms
    lb = np.maximum(q_lower[None] - Q, -max_step).ravel()
    ub = np.minimum(q_upper[None] - Q, max_step).ravel()
    dQ = np.diff(Q, axis=0)
    lv = (-dq_velocity_max - dQ).ravel()
    uv = (dq_velocity_max - dQ).ravel()
    term_rows, lc, uc = [], [], []
    for blk in pattern.constraint_blocks:
        if blk.name.endswith(NEAR_SUFFIX):
            J_near, u_near = near_contact_rows(residuals, blk, T, nj)
            term_rows.append(J_near.reshape(-1))
            lc.append(np.full(u_near.size, -UNUSED_SLOT))
            uc.append(u_near)
            continue
        res = next((c for c in cons if c.name == blk.name), None)
        if res is None or res.J is None or res.lower is None or res.upper is None:
            raise ValueError(f"build_qp: constraint term {blk.name!r} missing from residuals")
        if res.r.shape != (len(blk.knots), blk.m) or res.width != blk.width:
            raise ValueError(
                f"build_qp: constraint term {blk.name!r} has rows {res.r.shape} of width "
                f"{res.width}; its layout declares {(len(blk.knots), blk.m)} of width {blk.width}"
            )
        term_rows.append(res.J.reshape(-1))
        lc.append((res.lower - res.r).ravel())
        uc.append((res.upper - res.r).ravel())
    extra = [c.name for c in cons if c.name not in pattern.row_offset]
    if extra:
        raise ValueError(f"build_qp: constraint terms {extra} have no rows in the QP layout")
    if term_rows:
        A = _with_data(pattern.A_template, pattern.A_data(np.concatenate(term_rows)))
    else:
        A = _with_data(pattern.A_template, pattern.A_const_data.copy())
    l_all = np.concatenate([lb, lv, *lc])
    u_all = np.concatenate([ub, uv, *uc])
    costs = {r.name: r.cost() for r in residuals if r.kind == "cost"}
    meta = {
        "n_knots": T,
        "damping": damping,
        "costs": costs,
        "rows": {
            "bounds": (0, pattern.n_bound_rows),
            "velocity": (pattern.n_bound_rows, pattern.n_bound_rows + pattern.n_velocity_rows),
            **{
                b.name: (
                    pattern.row_offset[b.name],
                    pattern.row_offset[b.name] + b.m * len(b.knots),
                )
                for b in pattern.constraint_blocks
            },
        },
    }
    return QpProblem(P=P, q=grad.ravel(), A=A, l=l_all, u=u_all, meta=meta)


@dataclass(frozen=True)
class QpSolution:
    """QP outcome: ``x`` primal (n,), ``y`` dual (m,) in OSQP's sign convention
    (``P x + q + A' y = 0``), status, OSQP iterations, seconds, ``method`` ("osqp" or
    "direct")."""

    x: np.ndarray
    y: np.ndarray
    status: str
    iterations: int
    solve_time_s: float
    method: str = "osqp"

    @property
    def solved(self) -> bool:
        return self.status in ("solved", "solved inaccurate")


class QpSolver:
    """A persistent OSQP instance for one :class:`QpPattern`: setup once, then update().

    The same solver serves every SQP iteration of a grasp candidate, so OSQP's
    factorisation structure is built once per candidate (:meth:`reset` between them).
    """

    def __init__(
        self,
        pattern: QpPattern,
        *,
        eps_abs: float,
        eps_rel: float,
        max_iter: int,
        direct_first: bool = True,
        active_set_rounds: int = 0,
        backend: str = "osqp",
        active_set_max_rows: int = 400,
        dual_iterations: int = 0,
    ):
        if backend not in QP_BACKENDS:
            raise ValueError(f"QpSolver: backend {backend!r} is not one of {QP_BACKENDS}")
        self.pattern = pattern
        self.direct_first = direct_first
        self.active_set_rounds = active_set_rounds
        self.active_set_max_rows = active_set_max_rows
        self.backend = backend
        if backend == "osqp+piqp":
            max_iter = min(max_iter, HYBRID_OSQP_ITER)
        self.dual_iterations = dual_iterations
        self.n_direct = 0
        self.n_dual = 0
        self.n_osqp = 0
        self._piqp: _PiqpSolver | None = None
        self.settings = dict(
            eps_abs=eps_abs,
            eps_rel=eps_rel,
            max_iter=max_iter,
            verbose=False,
            polishing=False,
            warm_starting=True,
            adaptive_rho=True,
            check_termination=5,
        )
        self._solver: Any = None
        #: multipliers of the last QP solved (nonzero: the rows it held active), the warm
        #: start of the next active-set solve; None after :meth:`reset`
        self._y_active: np.ndarray | None = None
        self._spd: _SpdSolver | None = None
        self.n_setups = 0

    def reset(self) -> None:
        """Forget OSQP's iterate, step size and factorisation: the next QP sets it up anew.

        Called at the start of every grasp candidate, so a candidate's result depends on
        its own QPs only, never on the candidates solved before it in this process (the
        condition for optimizing them in parallel, ``strep.optimize.parallel``).
        """
        self._solver = None
        self._y_active = None

    def solve(
        self, problem: QpProblem, *, warm_start: tuple[np.ndarray, np.ndarray] | None
    ) -> QpSolution:
        t0 = time.perf_counter()
        if self.direct_first and self.pattern is not None:
            exact = self._solve_exact(problem)
            if exact is not None:
                self._y_active = exact[1]
                return QpSolution(
                    x=exact[0],
                    y=exact[1],
                    status="solved",
                    iterations=0,
                    solve_time_s=time.perf_counter() - t0,
                    method=exact[2],
                )
        self.n_osqp += 1
        if self.backend == "piqp":
            return self._piqp_solve(problem, t0)
        if self._solver is None:
            self._solver = import_osqp().OSQP()  # only when a QP needs it
            self._solver.setup(
                problem.P, problem.q, problem.A, problem.l, problem.u, **self.settings
            )
            self.n_setups += 1
        else:
            self._solver.update(
                Px=problem.P.data, Ax=problem.A.data, q=problem.q, l=problem.l, u=problem.u
            )
        if warm_start is not None:
            self._solver.warm_start(x=warm_start[0], y=warm_start[1])
        res = self._solver.solve(raise_error=False)
        status = str(res.info.status)
        x = np.asarray(res.x, dtype=float)
        y = np.asarray(res.y, dtype=float)
        if not np.all(np.isfinite(x)):
            x = np.zeros(problem.q.shape)
            y = np.zeros(problem.l.shape)
        if self.backend == "osqp+piqp" and status == "maximum iterations reached":
            return self._piqp_solve(problem, t0)
        self._y_active = _active_rows(y, problem.l, problem.u, self.settings["eps_abs"])
        return QpSolution(
            x=x,
            y=y,
            status=status,
            iterations=int(res.info.iter),
            solve_time_s=time.perf_counter() - t0,
        )

    def _solve_exact(self, problem: QpProblem) -> tuple[np.ndarray, np.ndarray, str] | None:
        """(x, y, method) by the direct path: the primal-dual rounds ("direct"), then the
        dual active-set method ("dual") on the same factorisation; None: OSQP's turn."""
        if self._spd is None:
            self._spd = _SpdSolver(self.pattern)
        factored = factor_qp(problem, self.pattern, self._spd)
        warm = self._y_active if self.active_set_rounds > 0 else None
        direct = solve_active_set_qp(
            problem,
            self.pattern,
            max_rounds=self.active_set_rounds,
            max_active=self.active_set_max_rows,
            spd=self._spd,
            warm=warm,
            factored=factored,
        )
        if direct is not None:
            self.n_direct += 1
            return direct[0], direct[1], "direct"
        if factored is None or self.dual_iterations <= 0:
            return None
        dual = solve_dual_active_set_qp(factored, max_iter=self.dual_iterations, warm=warm)
        if dual is None:
            return None
        self.n_dual += 1
        return dual[0], dual[1], "dual"

    def _piqp_solve(self, problem: QpProblem, t0: float) -> QpSolution:
        if self._piqp is None:
            self._piqp = _PiqpSolver(self.settings)
        return self._piqp.solve(problem, t0)


#: QP solvers behind :class:`QpSolver` (after the direct path): OSQP (ADMM, first order,
#: warm-started), PIQP (proximal interior point: an iteration count that does not grow
#: with the number of active bounds), or OSQP capped at ``HYBRID_OSQP_ITER`` iterations
def import_osqp() -> Any:
    """The ``osqp`` module, imported without jinja2 when jinja2 is not loaded yet.

    ``osqp.interface`` imports ``Environment``, ``PackageLoader`` and
    ``select_autoescape`` from jinja2 at import time for its C code generator only
    (``OSQP.codegen``), which strep never calls; jinja2's import is about 0.03-0.04 s
    CPU, paid in every candidate worker. During the import a stand-in module supplies
    the three names as forwarders that import the real jinja2 when first called; it is
    removed right after, so any later ``import jinja2`` gets the real package.
    """
    import sys
    import types

    if "osqp" in sys.modules or "jinja2" in sys.modules:
        import osqp

        return osqp

    def forward(name: str) -> Any:
        def call(*args: Any, **kwargs: Any) -> Any:
            import importlib

            return getattr(importlib.import_module("jinja2"), name)(*args, **kwargs)

        return call

    stand_in = types.ModuleType("jinja2")
    for name in ("Environment", "PackageLoader", "select_autoescape"):
        setattr(stand_in, name, forward(name))
    sys.modules["jinja2"] = stand_in
    try:
        import osqp
    finally:
        if sys.modules.get("jinja2") is stand_in:
            del sys.modules["jinja2"]
    return osqp


#: with PIQP for the QPs it does not finish ("osqp+piqp").
QP_BACKENDS = ("osqp", "piqp", "osqp+piqp")
HYBRID_OSQP_ITER = 200


class _PiqpSolver:
    """PIQP's sparse solver on the QP in OSQP form.

    Rows are split by kind: the identity rows (joint bounds and trust box) become PIQP's
    box ``x_l <= x <= x_u``, rows with ``l == u`` (the grasp) its equalities ``A x = b``,
    the rest (velocity limits) its two-sided inequalities ``h_l <= G x <= h_u``. The
    multipliers are mapped back to OSQP's convention ``P x + q + A' y = 0`` (y > 0 at an
    upper bound). The sparsity never changes, but PIQP is set up per solve: its update
    path re-factorises as much as a setup does and a set-up solver keeps state that would
    make a candidate's result depend on the one before.
    """

    def __init__(self, settings: dict[str, Any]):
        import piqp

        self._piqp = piqp
        self.eps_abs = float(settings["eps_abs"])
        self.eps_rel = float(settings["eps_rel"])
        self.max_iter = int(settings["max_iter"])

    def solve(self, problem: QpProblem, t0: float) -> QpSolution:
        n = problem.q.size
        A = problem.A.tocsr()
        lo, up = problem.l, problem.u
        rest = np.arange(n, A.shape[0])
        eq = rest[lo[rest] == up[rest]]
        ineq = rest[lo[rest] != up[rest]]
        solver = self._piqp.SparseSolver()
        st = solver.settings
        st.verbose = False
        st.eps_abs = self.eps_abs
        st.eps_rel = self.eps_rel
        st.max_iter = max(self.max_iter, 50)
        box_lo, box_up = lo[:n], up[:n]
        solver.setup(
            problem.P.copy(),  # PIQP's binding wants writeable index arrays
            problem.q,
            A[eq].tocsc() if eq.size else None,
            up[eq] if eq.size else None,
            A[ineq].tocsc() if ineq.size else None,
            np.maximum(lo[ineq], -1e30) if ineq.size else None,
            np.minimum(up[ineq], 1e30) if ineq.size else None,
            box_lo,
            box_up,
        )
        status = solver.solve()
        res = solver.result
        x = np.asarray(res.x, dtype=float)
        y = np.zeros(lo.shape)
        y[:n] = np.asarray(res.z_bu, dtype=float) - np.asarray(res.z_bl, dtype=float)
        if eq.size:
            y[eq] = np.asarray(res.y, dtype=float)
        if ineq.size:
            y[ineq] = np.asarray(res.z_u, dtype=float) - np.asarray(res.z_l, dtype=float)
        name = str(status).rsplit(".", 1)[-1]
        solved = name == "PIQP_SOLVED"
        if not np.all(np.isfinite(x)):
            x, y, solved = np.zeros(n), np.zeros(lo.shape), False
        return QpSolution(
            x=x,
            y=y,
            status="solved" if solved else f"piqp: {name}",
            iterations=int(res.info.iter),
            solve_time_s=time.perf_counter() - t0,
            method="piqp",
        )


class _SpdSolver:
    """Factorise-and-solve of the SPD matrix P with a fixed pattern.

    Uses QDLDL (sparse LDL', no BLAS threads; the symbolic factorisation is kept and only
    the numeric one redone per iteration). Without the ``qdldl`` package it falls back to
    LAPACK's banded Cholesky (fast single-threaded, but multi-threaded OpenBLAS makes it
    very slow on a loaded machine).
    """

    def __init__(self, pattern: QpPattern):
        self.pattern = pattern
        self._ldl: Any = None
        try:
            import qdldl

            self._qdldl: Any = qdldl
        except ImportError:  # pragma: no cover - qdldl ships with cvxpy here
            self._qdldl = None
        self._cho: np.ndarray | None = None
        self._U: sp.csc_matrix | None = None

    def factor(self, P_data: np.ndarray) -> None:
        if self._qdldl is not None:
            if self._U is None:
                self._U = self.pattern.P_template.copy()  # upper triangle, fixed pattern
            U = self._U
            U.data = P_data
            if self._ldl is None:
                self._ldl = self._qdldl.Solver(U, upper=True)
            else:
                self._ldl.update(U, upper=True)
        else:
            import scipy.linalg as sla

            self._cho = sla.cholesky_banded(self.pattern.P_banded(P_data), check_finite=False)

    def solve(self, b: np.ndarray) -> np.ndarray:
        if self._qdldl is not None:
            if b.ndim == 1:
                return np.asarray(self._ldl.solve(b))
            return np.stack([np.asarray(self._ldl.solve(b[:, k])) for k in range(b.shape[1])], 1)
        import scipy.linalg as sla

        assert self._cho is not None
        return np.asarray(sla.cho_solve_banded((self._cho, False), b, check_finite=False))

    def solve_rows(self, R: np.ndarray, out: np.ndarray) -> None:
        """``out[:, k] = P^-1 R[k]`` for the rows of R (k, n), C-contiguous: what
        ``solve(R.T)`` gives, the right-hand sides handed over without copies."""
        if self._qdldl is not None:
            for k in range(R.shape[0]):
                out[:, k] = self._ldl.solve(R[k])
        else:
            out[:] = self.solve(np.ascontiguousarray(R.T)).reshape(out.shape)


def _active_rows(y: np.ndarray, l: np.ndarray, u: np.ndarray, eps: float) -> np.ndarray:
    """OSQP's multipliers y (m,) with those below ``eps`` (relative to the largest) zeroed:
    the rows an ADMM solution holds at a bound, for warm-starting the active set."""
    scale = max(float(np.max(np.abs(y))) if y.size else 0.0, 1e-12)
    out = np.where(np.abs(y) > eps * scale, y, 0.0)
    out[l == u] = 0.0
    return np.asarray(out)


def solve_equality_qp(
    problem: QpProblem,
    pattern: QpPattern,
    *,
    tol: float = 1e-9,
    spd: _SpdSolver | None = None,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Exact solution when no inequality row is active, else None.

    Solves ``min 1/2 x'Px + q'x  s.t.  G x = b`` (G: the rows with l == u, the grasp) by
    a sparse factorisation of P and the Schur complement ``G P^-1 G'``; if that x
    satisfies every other row of ``l <= A x <= u`` within ``tol``, it is the QP's
    solution (the KKT conditions hold with zero multipliers on the inequalities).
    """
    return solve_active_set_qp(problem, pattern, max_rounds=0, tol=tol, spd=spd)


class _Rows:
    """The rows of a QP's A by kind, for the products of the active-set solve without
    sparse row indexing: the identity rows (bounds, trust box), the consecutive-knot
    differences (velocity) and the constraint-term rows (CSR, from
    :meth:`QpPattern.term_rows`). Every product equals the one of ``A.tocsr()`` bit for bit:
    scipy's CSR kernels sum a row's entries in column order starting from 0, so an
    identity row is ``0 + v_i`` and a velocity row ``(0 - v_k) + v_{k+nj}``."""

    def __init__(self, pattern: QpPattern, term: sp.csr_matrix):
        self.n = pattern.n_vars
        self.nj = pattern.n_joints
        self.first = pattern.n_bound_rows + pattern.n_velocity_rows
        self.term = term

    def _split(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sorted ``rows`` as (identity rows, velocity rows' first variable, term rows)."""
        a, b = np.searchsorted(rows, (self.n, self.first))
        return rows[:a], rows[a:b] - self.n, rows[b:] - self.first

    def _term(self, sub: np.ndarray) -> sp.csr_matrix:
        return self.term if sub.size == self.term.shape[0] else self.term[sub]

    def product(self, rows: np.ndarray, V: np.ndarray) -> np.ndarray:
        """``A[rows] @ V`` for sorted ``rows`` and V (n,) or (n, k) C-contiguous."""
        ids, vel, sub = self._split(rows)
        out = np.empty((rows.size, *V.shape[1:]))
        a, b = ids.size, ids.size + vel.size
        np.add(V[ids], 0.0, out=out[:a])
        np.subtract(0.0, V[vel], out=out[a:b])
        out[a:b] += V[vel + self.nj]
        if sub.size:
            self._term_times(self._term(sub), V, out[b:])
        return out

    def times(self, x: np.ndarray) -> np.ndarray:
        """``A @ x``."""
        n, nj, first = self.n, self.nj, self.first
        out = np.empty(first + self.term.shape[0])
        np.add(x, 0.0, out=out[:n])
        np.subtract(0.0, x[:-nj], out=out[n:first])
        out[n:first] += x[nj:]
        self._term_times(self.term, x, out[first:])
        return out

    @staticmethod
    def _term_times(M: sp.csr_matrix, V: np.ndarray, out: np.ndarray) -> None:
        """``out = M @ V`` by the kernel scipy's ``@`` calls (``csr_matvec`` or
        ``csr_matvecs`` into zeros), without its wrappers; scipy's own ``@`` when V is
        not a C-contiguous float64 array."""
        if not (V.dtype == np.float64 and V.flags.c_contiguous and M.dtype == np.float64):
            out[:] = np.asarray(M @ V)
            return
        out[:] = 0.0
        rows, cols = M.shape
        if V.ndim == 1:
            _sparsetools.csr_matvec(rows, cols, M.indptr, M.indices, M.data, V, out)
        else:
            k = V.shape[1]
            flat = out.reshape(-1)  # a view: out is a C-contiguous block of rows
            _sparsetools.csr_matvecs(rows, cols, k, M.indptr, M.indices, M.data, V.ravel(), flat)

    def dense(self, rows: np.ndarray) -> np.ndarray:
        """``A[rows].toarray()`` (len(rows), n) for sorted ``rows``."""
        ids, vel, sub = self._split(rows)
        R = np.zeros((rows.size, self.n))
        R[np.arange(ids.size), ids] = 1.0
        k = ids.size + np.arange(vel.size)
        R[k, vel] = -1.0
        R[k, vel + self.nj] = 1.0
        if sub.size:
            R[ids.size + vel.size :] = self._term(sub).toarray()
        return R


class _Columns:
    """The solved columns ``P^-1 A_i'`` of one QP's rows, computed once per row."""

    def __init__(self, spd: _SpdSolver, rows: _Rows | _SparseRows, n_rows: int):
        self.spd, self.rows = spd, rows
        self.slot = np.full(n_rows, -1, dtype=np.int64)
        self.buf = np.empty((rows.n, 0))
        self.used = 0

    def matrix(self, W: np.ndarray) -> np.ndarray:
        """``Y = P^-1 A_W'`` (n, |W|), C-contiguous; solves only the rows not seen yet."""
        new = W[self.slot[W] < 0]
        if new.size:
            if self.used + new.size > self.buf.shape[1]:
                grown = np.empty((self.rows.n, max(2 * (self.used + new.size), 64)))
                grown[:, : self.used] = self.buf[:, : self.used]
                self.buf = grown
            out = self.buf[:, self.used : self.used + new.size]
            self.spd.solve_rows(self.rows.dense(new), out)
            self.slot[new] = self.used + np.arange(new.size)
            self.used += new.size
        return np.take(self.buf, self.slot[W], axis=1)


class _SparseRows:
    """The products of the active-set solve for an A not of the pattern's layout: by
    sparse row indexing of ``A.tocsr()`` (the interface of :class:`_Rows`)."""

    def __init__(self, A: sp.csc_matrix):
        self.A = A.tocsr()
        self.n = int(A.shape[1])

    def product(self, rows: np.ndarray, V: np.ndarray) -> np.ndarray:
        """``A[rows] @ V``."""
        return np.asarray(self.A[rows] @ V)

    def times(self, x: np.ndarray) -> np.ndarray:
        """``A @ x``."""
        return np.asarray(self.A @ x)

    def dense(self, rows: np.ndarray) -> np.ndarray:
        """``A[rows].toarray()`` (len(rows), n)."""
        return np.asarray(self.A[rows].toarray())


@dataclass
class _Factored:
    """One QP's factorisation of P and its row products, shared by the primal-dual
    rounds (:func:`solve_active_set_qp`) and the dual active-set method
    (:func:`solve_dual_active_set_qp`) that follows them: ``x0 = -P^-1 q``, the solved
    columns ``P^-1 A_i'`` (each row's once per QP)."""

    rows: _Rows | _SparseRows
    columns: _Columns
    x0: np.ndarray
    l: np.ndarray
    u: np.ndarray


def factor_qp(
    problem: QpProblem, pattern: QpPattern, spd: _SpdSolver, *, general: bool = False
) -> _Factored | None:
    """Factorise P (``spd``) and solve ``x0``; None when P is not SPD, or when A is not of
    the pattern's layout (see :meth:`QpPattern.term_rows`) unless ``general`` (then the
    products index A's sparse rows, :class:`_SparseRows`)."""
    term = pattern.term_rows(problem.A)
    if term is None and not general:
        return None
    try:
        spd.factor(problem.P.data)
        x0 = -spd.solve(problem.q)
    except (np.linalg.LinAlgError, ValueError, RuntimeError):
        return None
    rows = _SparseRows(problem.A) if term is None else _Rows(pattern, term)
    return _Factored(rows, _Columns(spd, rows, problem.l.size), x0, problem.l, problem.u)


def solve_active_set_qp(
    problem: QpProblem,
    pattern: QpPattern,
    *,
    max_rounds: int = 10,
    max_active: int = 400,
    tol: float = 1e-9,
    spd: _SpdSolver | None = None,
    warm: np.ndarray | None = None,
    factored: _Factored | None = None,
) -> tuple[np.ndarray, np.ndarray] | None:
    """The QP's exact solution by a few rounds of a primal-dual active-set method, or None.

    Round 0 is the equality-constrained solve (only the l == u rows), or with ``warm``
    (m,), the multipliers of a previous solution of a QP with the same rows, that solve
    with the rows whose multiplier is nonzero held at the side its sign says (a warm
    start: the active set of one SQP step is mostly the one of the step before; the
    solution, if found, is the same). Each further round
    adds the violated inequality rows as equalities at the violated side and drops the
    active rows whose multiplier has the wrong sign, then re-solves
    ``x = x0 - Y lam`` with ``Y = P^-1 A_W'`` (one factorisation of P, cached solves)
    and ``(A_W Y) lam = A_W x0 - b_W``. Returns (x, y) only when the KKT conditions are
    verified (primal feasible within ``tol``, multipliers of the right sign; y in OSQP's
    convention: positive at an upper bound); None after ``max_rounds`` or beyond
    ``max_active`` active rows, so the caller falls back to OSQP. ``factored``: this
    problem's :func:`factor_qp` (else it is made here).
    """
    spd = spd if spd is not None else _SpdSolver(pattern)
    if factored is None:
        factored = factor_qp(problem, pattern, spd, general=True)
        if factored is None:
            return None
    side = _initial_sides(problem.l, problem.u, warm)
    return _primal_dual_rounds(factored, side, max_rounds, max_active, tol)


def _primal_dual_rounds(
    f: _Factored, side: np.ndarray, max_rounds: int, max_active: int, tol: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """The rounds of :func:`solve_active_set_qp` from the row sides ``side`` (changed).

    ``A_W x0`` is taken from ``A x0``, computed once: each row's product is taken on its
    own (:class:`_Rows`, :class:`_SparseRows`), so its bits are those of ``A_W @ x0``."""
    l, u, x0, rows = f.l, f.u, f.x0, f.rows
    Ax0 = rows.times(x0)
    bounds = (l, u, l - tol, u + tol)
    for round_ in range(max_rounds + 1):
        W = np.flatnonzero(side)
        lam = np.zeros(0)
        x = x0
        if W.size > max_active:
            return None
        if W.size:
            Y = f.columns.matrix(W)
            step = _multipliers(rows.product(W, Y), Ax0[W], side[W], l[W], u[W])
            if step is None:
                return None
            lam = step
            x = x0 - Y @ lam
        done = _kkt_round(x, rows.times(x), lam, W, side, bounds, round_ == max_rounds)
        if done is not None:
            return done or None
    return None


def _initial_sides(l: np.ndarray, u: np.ndarray, warm: np.ndarray | None) -> np.ndarray:
    """Row sides of round 0: 0 free, +1 upper, -1 lower (``warm``'s signs), 2 equality."""
    side = np.zeros(l.size, dtype=np.int8)
    if warm is not None and warm.shape == l.shape:
        side[warm > 0] = 1
        side[warm < 0] = -1
    side[l == u] = 2
    return side


def _multipliers(
    S: np.ndarray, AWx0: np.ndarray, side_W: np.ndarray, l_W: np.ndarray, u_W: np.ndarray
) -> np.ndarray | None:
    """``lam`` of ``(A_W Y) lam = A_W x0 - b_W`` (S = A_W Y), lightly regularised; None
    when singular."""
    b = np.where(side_W == -1, l_W, u_W)
    reg = 1e-12 * max(float(np.trace(S)) / side_W.size, 1.0)
    try:
        return np.asarray(np.linalg.solve(S + reg * np.eye(side_W.size), AWx0 - b))
    except np.linalg.LinAlgError:
        return None


def _kkt_round(
    x: np.ndarray,
    Ax: np.ndarray,
    lam: np.ndarray,
    W: np.ndarray,
    side: np.ndarray,
    bounds: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    last: bool,
) -> tuple[np.ndarray, np.ndarray] | tuple[()] | None:
    """One round's KKT test: (x, y) when verified; ``()`` (give up) when x is not finite
    or this was the ``last`` round; else None after moving ``side`` (violated rows held,
    wrong-signed ones freed) for the next round. ``bounds``: l, u and l - tol, u + tol."""
    if not np.all(np.isfinite(x)):
        return ()
    l, _, l_tol, u_tol = bounds
    free = side == 0
    low = free & (Ax < l_tol)
    high = free & (Ax > u_tol)
    dual_tol = 1e-9 * max(1.0, float(np.max(np.abs(lam))) if lam.size else 1.0)
    sW = side[W]
    wrong = W[((sW == 1) & (lam < -dual_tol)) | ((sW == -1) & (lam > dual_tol))]
    if not low.any() and not high.any() and wrong.size == 0:
        y = np.zeros(l.shape)
        y[W] = lam
        return x, y
    if last:
        return ()
    side[low] = -1
    side[high] = 1
    side[wrong] = 0
    return None


def solve_dual_active_set_qp(
    f: _Factored, *, max_iter: int, tol: float = 1e-9, warm: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray] | None:
    """The QP's exact solution by Goldfarb and Idnani's dual active-set method, or None.

    Starts at the equality-constrained optimum (the l == u rows, the grasp), a point that
    is dual feasible, or with ``warm`` (a previous QP's multipliers) at the optimum with
    its rows held too, less those whose multiplier then has the wrong sign (dropped one at
    a time, the most negative first; a cold start when they are dependent). Each
    iteration takes the most violated row and moves its multiplier up from 0 while the
    active rows stay at their bounds, dropping an active row whose multiplier reaches 0
    on the way, until the row is met (then held). No cycling: the dual objective rises at
    every step (D. Goldfarb, A. Idnani, "A numerically stable dual method for solving
    strictly convex quadratic programs", Math. Programming 27, 1983). One solve
    ``P^-1 a_p`` per row taken (shared with the primal-dual rounds through ``f``), dense
    updates of ``(A_J P^-1 A_J')^-1`` otherwise. The active set found is solved once more
    exactly and its KKT conditions verified by the primal-dual rounds (a few, for rows
    within rounding of their bound); None after ``max_iter`` iterations (each row added
    or dropped counts), when a row cannot be met (infeasible QP) or when the check
    fails, so the caller falls back to OSQP.
    """
    eq = np.nonzero(f.l == f.u)[0]
    das = _DualActiveSet(f)
    held = np.zeros(0, dtype=np.int64)
    if warm is not None and warm.shape == f.l.shape:
        held = np.nonzero((warm != 0) & (f.l != f.u))[0]
    if not (held.size and das.start(eq, held, np.sign(warm[held]).astype(np.int8))):  # type: ignore[index]
        das = _DualActiveSet(f)
        if not das.start(eq, held[:0], np.zeros(0, dtype=np.int8)):
            return None
    for _ in range(max_iter):
        p = das.most_violated(0.1 * tol)
        if p < 0:
            side = np.zeros(f.l.size, dtype=np.int8)
            side[das.J[: das.k]] = das.sig[: das.k]
            side[eq] = 2
            return _primal_dual_rounds(f, side, 5, f.l.size, tol)
        if not das.take(p, max_iter):
            return None
    return None


class _DualActiveSet:
    """The iterate of :func:`solve_dual_active_set_qp`: active rows ``J[:k]`` with
    sides ``sig`` (+1 upper, -1 lower, 0 equality) and multipliers ``y`` (OSQP's
    convention), ``Yb[:, :k] = P^-1 A_J'``, ``M = (A_J P^-1 A_J')^-1``, x and A x."""

    def __init__(self, f: _Factored):
        self.f = f
        n, m = f.x0.size, f.l.size
        self.J = np.zeros(m, dtype=np.int64)
        self.sig = np.zeros(m, dtype=np.int8)
        self.y = np.zeros(m)
        self.k = 0
        self.Yb = np.zeros((n, 64), order="F")
        self.M = np.zeros((0, 0))
        self.lo = f.l.copy()  # -inf at active rows: only free rows are violated
        self.hi = f.u.copy()
        self.x = f.x0
        self.Ax = np.zeros(m)
        self.iterations = 0

    def start(self, eq: np.ndarray, held: np.ndarray, sides: np.ndarray) -> bool:
        """The optimum with the rows ``eq`` and ``held`` (at the bound ``sides`` says)
        as equalities, less the held rows whose multiplier has the wrong sign; False
        when the rows are dependent (S not positive definite)."""
        f = self.f
        W = np.concatenate([eq, held])
        order = np.argsort(W, kind="stable")
        W, sig = W[order], np.concatenate([np.zeros(eq.size, np.int8), sides])[order]
        if W.size:
            Y = f.columns.matrix(W)
            S = f.rows.product(W, Y)
            try:
                piv = np.diag(np.linalg.cholesky(S)) ** 2
                self.M = np.linalg.inv(S)
            except np.linalg.LinAlgError:
                return False
            if piv.min() <= 1e-12 * piv.max():
                return False
            self._grow(W.size)
            k = self.k = W.size
            self.J[:k], self.sig[:k] = W, sig
            self.Yb[:, :k] = Y
            self.lo[W], self.hi[W] = -np.inf, np.inf
            g = f.rows.product(W, f.x0) - np.where(sig == -1, f.l[W], f.u[W])
            self._dual_feasible(g)
            self.x = f.x0 - self.Yb[:, : self.k] @ self.y[: self.k]
        self.Ax = f.rows.times(self.x)
        return bool(np.all(np.isfinite(self.x)))

    def _dual_feasible(self, g: np.ndarray) -> None:
        """``y = M g`` (g = A_J x0 - b_J), dropping the held row with the most negative
        signed multiplier until none is negative."""
        while True:
            k = self.k
            y = self.M @ g[:k]
            signed = self.sig[:k] * y
            j = int(np.argmin(signed))
            if self.sig[j] == 0 or signed[j] >= 0:
                self.y[:k] = y
                return
            g[j] = g[k - 1]
            self._drop(j)

    def most_violated(self, tol: float) -> int:
        """The free row violated most (> tol), or -1; its side in ``self._side``."""
        vl = self.lo - self.Ax
        vh = self.Ax - self.hi
        il, ih = int(np.argmax(vl)), int(np.argmax(vh))
        if max(vl[il], vh[ih]) <= tol:
            return -1
        self._side = 1 if vh[ih] >= vl[il] else -1
        return ih if self._side == 1 else il

    def take(self, p: int, max_iter: int) -> bool:
        """Raise row p's multiplier until p is met (then held), dropping the active rows
        whose multiplier reaches 0; False when p cannot be met or beyond ``max_iter``."""
        f, s = self.f, self._side
        bound = f.u[p] if s == 1 else f.l[p]
        yp = f.columns.matrix(np.array([p]))[:, 0]
        Ayp = f.rows.times(yp)
        mult = 0.0
        while self.iterations < max_iter:
            self.iterations += 1
            k = self.k
            r = self.M @ Ayp[self.J[:k]]
            z = yp - self.Yb[:, :k] @ r
            Az = f.rows.times(z)
            # t2: the full step meets row p; t1: the first active multiplier reaching 0
            t2 = s * (self.Ax[p] - bound) / Az[p] if Az[p] > 1e-12 * Ayp[p] else np.inf
            t1, j = self._ratio(s * r)
            t = min(t1, t2)
            if not np.isfinite(t):
                return False
            self.x = self.x - (s * t) * z
            self.Ax = self.Ax - (s * t) * Az
            self.y[:k] -= (s * t) * r
            mult += s * t
            if t2 <= t1:
                self._add(p, s, mult, yp, r, float(Az[p]))
                return True
            self._drop(j)
        return False

    def _ratio(self, d: np.ndarray) -> tuple[float, int]:
        """Largest step before an active inequality's multiplier changes sign: rows with
        ``sig * d > 0`` lose ``sig * y`` at that rate. (inf, -1) when none does."""
        k = self.k
        sig = self.sig[:k].astype(float)
        rate = sig * d
        falling = rate > 0
        if not falling.any():
            return np.inf, -1
        ratio = np.full(k, np.inf)
        ratio[falling] = sig[falling] * self.y[:k][falling] / rate[falling]
        j = int(np.argmin(ratio))
        return max(float(ratio[j]), 0.0), j

    def _grow(self, k: int) -> None:
        if k > self.Yb.shape[1]:
            Yb = np.zeros((self.Yb.shape[0], 2 * k), order="F")
            Yb[:, : self.k] = self.Yb[:, : self.k]
            self.Yb = Yb

    def _add(self, p: int, s: int, mult: float, yp: np.ndarray, r: np.ndarray, nz: float) -> None:
        """Hold row p: bordered inverse of ``A_J P^-1 A_J'`` (Schur complement nz)."""
        k = self.k
        self._grow(k + 1)
        M = np.empty((k + 1, k + 1))
        M[:k, :k] = self.M + np.outer(r, r) / nz
        M[:k, k] = M[k, :k] = -r / nz
        M[k, k] = 1.0 / nz
        self.M = M
        self.Yb[:, k] = yp
        self.J[k], self.sig[k], self.y[k] = p, s, mult
        self.lo[p], self.hi[p] = -np.inf, np.inf
        self.k = k + 1

    def _drop(self, j: int) -> None:
        """Free the active row at position j (its multiplier is 0): downdate M, move the
        last active row into its place."""
        k, f = self.k, self.f
        row = self.J[j]
        self.lo[row], self.hi[row] = f.l[row], f.u[row]
        mj = self.M[:, j].copy()
        M = self.M - np.outer(mj, mj) / mj[j]
        last = k - 1
        for a in (self.J, self.sig, self.y):
            a[j] = a[last]
        self.Yb[:, j] = self.Yb[:, last]
        M[j, :] = M[last, :]
        M[:, j] = M[:, last]
        self.M = M[:last, :last].copy()
        self.k = last


def solve_qp(
    problem: QpProblem,
    *,
    warm_start: tuple[np.ndarray, np.ndarray] | None = None,
    solver: QpSolver | None = None,
    pattern: QpPattern | None = None,
    eps_abs: float = 1e-7,
    eps_rel: float = 1e-7,
    max_iter: int = 4000,
) -> QpSolution:
    """Solve one QP with OSQP; reuse ``solver`` (update, no re-setup) when given."""
    if solver is None:
        if pattern is None:
            # a throw-away pattern-less solver: set up directly on this problem
            pattern_any: Any = None
            solver = QpSolver(pattern_any, eps_abs=eps_abs, eps_rel=eps_rel, max_iter=max_iter)
        else:
            solver = QpSolver(pattern, eps_abs=eps_abs, eps_rel=eps_rel, max_iter=max_iter)
    return solver.solve(problem, warm_start=warm_start)
