"""How well the SQP's Gauss-Newton model predicts the hinge terms at its trial points.

    .venv/bin/python benchmarks/hinge_linearisation.py DIR [part.section.field=VALUE ...]

Replays every ``select_grasp`` input in ``DIR`` (``replay_candidates.py capture``; the
settings applied as there) and, at every SQP trial point (the QP step, clipped to the
box, before the second-order correction), compares per hinge term (scene, table,
self-collision) the cost the QP's model predicts from the current point's rows
(``sum w (r + J dq)^2``, and with the hinge kept, ``sum w max(r + J dq, 0)^2``) with the
actual cost, split into the cost at the knots that had rows at the current point and at
the knots that had none. For the scene term's robot elements it also compares, row by
row (knot, element active at the current point), the predicted change of the gap
(``J dq``) with the actual one, against the element's displacement over its distance to
the scene (``|dp| / phi``, phi the distance of the element's centre at the current
point), and the turn of the field's gradient. Rejected and accepted steps are reported
apart; "hinge-caused" = a rejected step at which a hinge term's cost rose.
"""

from __future__ import annotations

import collections
import itertools
import os
import pickle
import sys
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before numpy loads BLAS, or it has no effect
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

HINGE = ("scene", "table", "self_collision")
RATIO_BINS = (0.0, 0.05, 0.1, 0.2, 0.5, 1.0, np.inf)


def _predicted(res: Any, dq: np.ndarray) -> np.ndarray:
    """r + J dq (n, m) of a residual's rows for the step dq (T, nj)."""
    if res.J is None or not res.r.shape[0]:
        return np.asarray(res.r)
    w, nj = res.width, dq.shape[1]
    T = dq.shape[0]
    idx = res.knots[:, None] + np.arange(w)[None]
    blk = dq[np.minimum(idx, T - 1)] * (idx < T)[:, :, None]
    return np.asarray(res.r + np.einsum("nmj,nj->nm", res.J, blk.reshape(len(res.knots), w * nj)))


def _per_knot(res: Any, T: int, r: np.ndarray | None = None) -> np.ndarray:
    """The hinge cost sum w max(r, 0)^2 per knot (T,)."""
    r = res.r if r is None else r
    c = (res.weight * np.maximum(r, 0.0) ** 2).sum(axis=1)
    return np.bincount(res.knots, weights=c, minlength=T)


def _term_record(name: str, r0: Any, r1: Any, dq: np.ndarray) -> dict[str, float]:
    T = dq.shape[0]
    pr = _predicted(r0, dq)
    k0 = np.zeros(T, bool)
    k0[r0.knots] = True
    act = _per_knot(r1, T)
    return dict(
        cur=r0.cost(),
        pred_gn=float(np.sum(r0.weight * pr**2)),
        pred_hinge=float(_per_knot(r0, T, pr).sum()),
        act=r1.cost(),
        act_old_knots=float(act[k0].sum()),
        act_new_knots=float(act[~k0].sum()),
    )


def _scene_rows(term: Any, ev0: Any, ev1: Any, r0: Any, dq: np.ndarray) -> dict[str, np.ndarray]:
    """Per robot-element row active at the current point: predicted and actual gap change,
    phi, displacement, gradient turn (cos), and the actual cost of the pairs that were
    not active at the current point."""
    cl = term.clearance
    g0, p0, n0, _, c0, h0 = cl.gaps(ev0.kin, cull=False)
    g1, p1, n1, _, c1, h1 = cl.gaps(ev1.kin, cull=False)
    t, e = np.nonzero(g0 > 0)
    pr = _predicted(r0, dq)[: t.size, 0]
    lin = pr - r0.r[: t.size, 0]
    act = g1[t, e] - g0[t, e]
    phi = cl.bound[e] - g0[t, e]
    disp = np.linalg.norm(c1[t, e] - c0[t, e], axis=1)
    cos = np.sum(n0[t, e] * n1[t, e], axis=1) / np.maximum(
        np.linalg.norm(n0[t, e], axis=1) * np.linalg.norm(n1[t, e], axis=1), 1e-12
    )
    new = (g1 > 0) & ~(g0 > 0) & np.isfinite(g1)
    new_cost = float(cl.weight * np.sum(g1[new] ** 2))
    tn, en = np.nonzero(new)
    knot_step = np.abs(dq).max(axis=1)
    with np.errstate(invalid="ignore"):
        new_disp = np.linalg.norm(c1[tn, en] - c0[tn, en], axis=1)
    old_cost = float(cl.weight * np.sum(np.maximum(g1[t, e], 0.0) ** 2))
    return dict(
        lin=lin,
        act=act,
        phi=phi,
        disp=disp,
        cos=cos,
        w=np.full(t.size, cl.weight),
        g0=g0[t, e],
        new_cost=np.array([new_cost]),
        old_cost=np.array([old_cost]),
        new_count=np.array([int(new.sum())]),
        new_clear=-g0[tn, en],
        new_gap1=g1[tn, en],
        new_disp=new_disp,
        new_knot_step=knot_step[tn],
        new_knot_rank=_rank(knot_step)[tn],
        **_held_new(p0, p1, h0, h1, knot_step, cl.weight),
    )


def _held_new(
    p0: np.ndarray, p1: np.ndarray, h0: np.ndarray, h1: np.ndarray, knot_step: np.ndarray, w: float
) -> dict[str, np.ndarray]:
    """The held points active at the trial but not at the current point: their
    clearance before (m), displacement (m), the knot's step (rad), and their cost."""
    new = (p1 > 0) & ~(p0 > 0)
    old = p0 > 0
    tn, kn = np.nonzero(new)
    return dict(
        hnew_clear=-p0[tn, kn],
        hnew_disp=np.linalg.norm(h1[tn, kn] - h0[tn, kn], axis=1),
        hnew_knot_step=knot_step[tn],
        hnew_cost=np.array([w * float(np.sum(p1[new] ** 2))]),
        hold_cost=np.array([w * float(np.sum(np.maximum(p1[old], 0.0) ** 2))]),
    )


def _rank(x: np.ndarray) -> np.ndarray:
    """Each knot's step as a fraction of the largest knot step of the trial."""
    return x / max(float(x.max()), 1e-12)


def _instrument(log: list) -> None:
    """Wrap ``sqp._trial_point``: evaluate the raw trial point and log the records."""
    import strep.optimize.sqp as sqp

    inner, inner_eval = sqp._trial_point, sqp._evaluate
    calls = collections.Counter()

    def evaluate(*a: Any, **k: Any) -> Any:
        calls["n"] += 1
        return inner_eval(*a, **k)

    sqp._evaluate = evaluate  # type: ignore[assignment]

    def trial(ctx: Any, terms: Any, st: Any, box: Any, dQ: np.ndarray) -> Any:
        Q_raw = np.clip(st.Q + dQ, box.lo, box.hi)
        ev_raw = sqp._evaluate(ctx, terms, Q_raw, box.v_step)
        n0 = calls["n"]
        Q_new, ev_new, ev_first = inner(ctx, terms, st, box, dQ)
        dq = Q_raw - st.Q
        m_old = st.ev.merit(st.rho)
        hinge_rise = sum(
            r1.cost() - r0.cost()
            for r0, r1 in zip(st.ev.residuals, ev_raw.residuals, strict=True)
            if r0.name in HINGE
        )
        rec: dict[str, Any] = dict(
            rejected=not (
                st.ev.merit(st.rho) - ev_new.merit(st.rho) > -1e-12 * abs(st.ev.merit(st.rho))
            ),
            step=float(np.abs(dq).max()),
            terms={},
            soc_evals=calls["n"] - n0 - 1,
            raw_worse=ev_raw.merit(st.rho) > m_old,
            hinge_rise_rel=hinge_rise / max(abs(m_old), 1e-12),
            rest_rel=(ev_raw.merit(st.rho) - m_old - hinge_rise) / max(abs(m_old), 1e-12),
        )
        for term, r0, r1 in zip(terms, st.ev.residuals, ev_raw.residuals, strict=True):
            if r0.name in HINGE:
                rec["terms"][r0.name] = _term_record(r0.name, r0, r1, dq)
                if r0.name == "scene" and r0.r.shape[0]:
                    rec["scene_rows"] = _scene_rows(term, st.ev, ev_raw, r0, dq)
        log.append(rec)
        return Q_new, ev_new, ev_first

    sqp._trial_point = trial  # type: ignore[assignment]


def _rose(rec: dict) -> list[str]:
    return [n for n, t in rec["terms"].items() if t["act"] > t["cur"] * 1.0001 + 1e-9]


def _summary(label: str, recs: list[dict]) -> None:
    print(f"\n== {label}: {len(recs)} trial points")
    tot: collections.Counter = collections.Counter()
    for rec in recs:
        for n, t in rec["terms"].items():
            for k, v in t.items():
                tot[(n, k)] += v
    for n in HINGE:
        if (n, "cur") not in tot:
            continue
        c = {
            k: tot[(n, k)]
            for k in ("cur", "pred_gn", "pred_hinge", "act", "act_old_knots", "act_new_knots")
        }
        print(
            f"  {n}: cost at current {c['cur']:.4g}, predicted GN {c['pred_gn']:.4g} "
            f"(hinge {c['pred_hinge']:.4g}), actual {c['act']:.4g} = "
            f"{c['act_old_knots']:.4g} at knots with rows + {c['act_new_knots']:.4g} at knots "
            "without"
        )
    rows = [r["scene_rows"] for r in recs if "scene_rows" in r]
    if not rows:
        return
    cat = {k: np.concatenate([r[k] for r in rows]) for k in rows[0]}
    print(
        f"  scene, robot elements: actual cost at the trial of the pairs active before "
        f"{cat['old_cost'].sum():.4g}, of newly active pairs {cat['new_cost'].sum():.4g} "
        f"({int(cat['new_count'].sum())} pairs)"
    )
    print(
        f"  scene, held points: actual cost of points active before {cat['hold_cost'].sum():.4g}, "
        f"newly active {cat['hnew_cost'].sum():.4g} ({cat['hnew_clear'].size} points)"
    )
    for lab, pre in (("robot elements", "new"), ("held points", "hnew")):
        c = cat[f"{pre}_clear"]
        if not c.size:
            continue
        q = lambda x: ", ".join(f"{v:.3g}" for v in np.percentile(x, (10, 50, 90)))  # noqa: E731
        print(
            f"  newly active {lab}: clearance before mm p10/50/90 {q(1000 * c)}; displacement mm "
            f"{q(1000 * cat[f'{pre}_disp'])}; knot step rad {q(cat[f'{pre}_knot_step'])}"
        )
    ratio = cat["disp"] / np.maximum(cat["phi"], 1e-6)
    err = cat["act"] - cat["lin"]
    print(
        "  |dp|/phi bin: rows, median |dp| mm, median phi mm, median |err|/|pred|, "
        "share act>pred (gap rose more), median grad cos, sum w*(act^2 - pred^2)+"
    )
    for lo, hi in itertools.pairwise(RATIO_BINS):
        m = (ratio >= lo) & (ratio < hi)
        if not m.any():
            continue
        rel = np.abs(err[m]) / np.maximum(np.abs(cat["lin"][m]), 1e-9)
        g1a = np.maximum(cat["g0"][m] + cat["act"][m], 0.0)
        g1p = np.maximum(cat["g0"][m] + cat["lin"][m], 0.0)
        extra = float(np.sum(cat["w"][m] * (g1a**2 - g1p**2)))
        print(
            f"    [{lo:.2f}, {hi:.2f}): {int(m.sum())}, {1000 * np.median(cat['disp'][m]):.2f}, "
            f"{1000 * np.median(cat['phi'][m]):.1f}, {np.median(rel):.3g}, "
            f"{np.mean(err[m] > 0):.2f}, {np.median(cat['cos'][m]):.4f}, {extra:.4g}"
        )


def main() -> None:
    sys.path.insert(0, str(Path(__file__).parent))
    import replay_candidates as rc

    import strep.optimize.select as select

    directory, sets = Path(sys.argv[1]), sys.argv[2:]
    log: list = []
    _instrument(log)
    for f in sorted(directory.glob("*.pkl")):
        with open(f, "rb") as fh:
            a, k = pickle.load(fh)
        k["settings"] = rc._settings(k["settings"], sets)
        select.select_grasp(*a, **k)
    rej = [r for r in log if r["rejected"]]
    hinge = [r for r in rej if _rose(r) and r["step"] <= 0.5]
    print(
        f"trial points {len(log)}, rejected {len(rej)}, hinge cost rose (step <= 0.5 rad) "
        f"{len(hinge)}"
    )
    _summary("rejected, hinge cost rose, step <= 0.5 rad", hinge)
    _summary("accepted", [r for r in log if not r["rejected"]])
    _soc_summary(log)


def _soc_summary(log: list[dict]) -> None:
    """Trial points whose raw QP step raised the merit (the correction ran): how many the
    correction rescued, by how much the hinge terms alone raised the merit (relative)."""
    print(
        "\n== corrections (raw step raised the merit): hinge rise / merit, trials, rescued, "
        "correction evaluations"
    )
    ran = [r for r in log if r["raw_worse"]]
    edges = (-np.inf, 1e-9, 0.01, 0.1, 1.0, 10.0, np.inf)
    for lo, hi in itertools.pairwise(edges):
        b = [r for r in ran if lo <= r["hinge_rise_rel"] < hi]
        if b:
            print(
                f"  [{lo:.3g}, {hi:.3g}): {len(b)}, {sum(not r['rejected'] for r in b)}, "
                f"{sum(r['soc_evals'] for r in b)}"
            )


if __name__ == "__main__":
    main()
