"""Grasp selection jointly with trajectory optimization (paper Sec. III.E).

For each grasp candidate i (a TCP pose at the initial object pose) the complete joint
trajectory Q_i* is optimized under a rigid no-slip grasp; infeasible candidates are
rejected with reasons. The *selection cost* c_i is the optimized objective itself,
``lambda_p E_pos + lambda_o E_ori + E_robot`` (penalties included).

**Reach within the cues' uncertainty.** Before any QP is built, a candidate whose pose
has no IK solution, or only one with a joint within 0.05 rad of its limit, is searched
within its own uncertainty (approach tilt, roll about the approach, slide along the
gripped part; ``strep.optimize.variants``, IK-only screening of at most 32 variants).
The first variant reachable with margin is optimized in its place
(``CandidateResult.variant`` says which); with none reachable the candidate is rejected
with the nominal IK miss and the region searched.

**Ranking the feasible candidates** (``rank_candidates``, pure; uses the candidates'
``GraspUncertainty`` from grounding). Risk of a candidate, from its 1-sigma opening and
approach angles and its jaw margin m (worst case over the opening's uncertainty):

    r_i = (sigma_open / 15 deg)^2 + (sigma_approach / 15 deg)^2 + (max(0, 10 mm - m) / 10 mm)^2
          + (max(0, 0.05 rad - g) / 0.05 rad)^2

with g the trajectory's joint-limit margin (the smallest distance of any knot's joint
from its position limit, rad; 0.05 rad is the reach margin of ``variants.py``): a
trajectory that rests on a position limit makes the timed plan interpolate knots at the
limit with a shape-preserving (C1) spline instead of the C2 one the optimizer's knots
were tracked for, and the robot has no room left there to correct.

1. *Ill-posed last.* A candidate grounding marked ``ill_posed`` (a direction sigma over
   15 deg, or jaws that may not fit) is ranked after every well-posed feasible one,
   whatever its cost: its cost was evaluated at a direction its cue does not determine,
   so a lower cost there is not evidence that the grasp is better. It is used only when
   no well-posed candidate is feasible.
2. *Near-ties go to the better-posed.* Within the better tier, with c_min the lowest
   cost, the candidates with ``c_i <= c_min (1 + TIE_BAND_REL)`` (5 %) are near-ties;
   among them the lowest ``(c_i - c_min) / (TIE_BAND_REL c_min) + r_i`` wins: a cost
   difference across the whole band weighs as much as one unit of risk (one sigma at
   the ill-posed threshold).
3. *Outside the band cost decides.* Candidates costlier than the band follow, by cost.

Both 180-deg twins of a proposal share its uncertainty, so between twins cost and the
joint-limit margin decide.
A candidate without an uncertainty record (a binding from before it was recorded) has
risk 0 and counts as well posed.

Shared across candidates: the Panda and sphere models, the knot schedule, the QP
sparsity pattern and one OSQP instance (set up once, then only updated).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from strep.optimize.coarse import coarse_context, optimize_coarse_to_fine
from strep.optimize.gripper_fit import (
    FitSearch,
    best_opening,
    fits_any,
    gripper_hulls,
    openings,
)
from strep.optimize.parallel import candidate_workers, optimize_parallel
from strep.optimize.problem import grasp_transform
from strep.optimize.result import CandidateResult, Selection, Status
from strep.optimize.robot import RobotModel
from strep.optimize.scene_variants import BAR_TILTS_DEG as BAR_TILTS
from strep.optimize.scene_variants import grasp_penetration, is_bar, turn_about_bar
from strep.optimize.settings import OptimizerSettings
from strep.optimize.sqp import OptimizerContext, optimize_candidate
from strep.optimize.variants import JOINT_MARGIN_RAD, joint_margin, search_variant
from strep.skill.models import GraspUncertainty
from strep.transfer.reference import ObjectReference

if TYPE_CHECKING:
    from strep.grounding.occupancy import SceneOccupancy

#: The paper proposes three grasps per object; more than six is almost surely a mistake.
MAX_CANDIDATES = 6
#: Relative cost band of near-ties (see the module docstring).
TIE_BAND_REL = 0.05
#: The angle sigma that counts as one unit of risk [deg] (= grounding's ill-posed threshold).
RISK_SIGMA_DEG = 15.0
#: Turns about the bar that fit, optimized when the nominal grasp does not fit; the
#: cheapest is used (a larger turn may keep the hand farther from the scene).
FIT_TURNS = 2
#: Jaw margin below which risk grows [m].
RISK_JAW_MARGIN_M = 0.01
#: Joint-limit margin of the trajectory below which risk grows [rad] (= the reach margin
#: of :mod:`strep.optimize.variants`).
RISK_LIMIT_MARGIN_RAD = JOINT_MARGIN_RAD


def grasp_risk(unc: GraspUncertainty | None) -> float:
    """r_i of the module docstring (0 for an unknown uncertainty)."""
    if unc is None:
        return 0.0
    r = (unc.opening_sigma_deg / RISK_SIGMA_DEG) ** 2 + (
        unc.approach_sigma_deg / RISK_SIGMA_DEG
    ) ** 2
    if unc.jaw_margin_m is not None:
        r += (max(0.0, RISK_JAW_MARGIN_M - unc.jaw_margin_m) / RISK_JAW_MARGIN_M) ** 2
    return float(r)


def limit_margin_risk(margin_rad: float | None) -> float:
    """The joint-limit part of r_i: (max(0, 0.05 rad - g) / 0.05 rad)^2 (0 when unknown)."""
    if margin_rad is None or not np.isfinite(margin_rad):
        return 0.0
    return float((max(0.0, RISK_LIMIT_MARGIN_RAD - margin_rad) / RISK_LIMIT_MARGIN_RAD) ** 2)


def _rounded(x: float | None) -> float | None:
    return None if x is None else round(float(x), 4)


def _posed(unc: GraspUncertainty | None) -> str:
    if unc is None:
        return "uncertainty unknown"
    return f"opening +-{unc.opening_sigma_deg:.0f} deg, approach +-{unc.approach_sigma_deg:.0f} deg"


def rank_candidates(
    costs: Sequence[float],
    feasible: Sequence[bool],
    uncertainties: Sequence[GraspUncertainty | None],
    *,
    tie_band_rel: float = TIE_BAND_REL,
    limit_margins: Sequence[float | None] | None = None,
) -> tuple[list[int], list[dict[str, Any]]]:
    """(feasible candidates best first, one ranking entry per candidate); see the module
    docstring for the rule. ``limit_margins``: g per candidate [rad] (None: unknown).
    Pure: no optimization."""
    n = len(costs)
    margins = list(limit_margins) if limit_margins is not None else [None] * n
    if not (len(feasible) == len(uncertainties) == len(margins) == n):
        raise ValueError(
            "rank_candidates: costs, feasible, uncertainties and margins differ in length"
        )
    risk = [
        grasp_risk(u) + limit_margin_risk(g) for u, g in zip(uncertainties, margins, strict=True)
    ]
    ill = [bool(u is not None and u.ill_posed) for u in uncertainties]
    ok = [i for i in range(n) if feasible[i] and np.isfinite(costs[i])]
    well = [i for i in ok if not ill[i]]
    tiers = [well, [i for i in ok if ill[i]]] if well else [ok]
    order: list[int] = []
    in_band = [False] * n
    score = [float("nan")] * n
    for tier in tiers:
        if not tier:
            continue
        c_min = min(costs[i] for i in tier)
        width = tie_band_rel * abs(c_min) + 1e-12
        band = [i for i in tier if costs[i] <= c_min + width]
        for i in band:
            in_band[i] = True
            score[i] = (costs[i] - c_min) / width + risk[i]
        rest = sorted((i for i in tier if i not in band), key=lambda i: (costs[i], i))
        order += sorted(band, key=lambda i: (score[i], costs[i], i)) + rest
    ranking: list[dict[str, Any]] = []
    best = order[0] if order else None
    for i in range(n):
        entry: dict[str, Any] = {
            "risk": round(risk[i], 4),
            "ill_posed": ill[i],
            "in_tie_band": in_band[i],
            "rank": order.index(i) if i in order else None,
            "limit_margin_rad": _rounded(margins[i]),
        }
        entry["verdict"] = _verdict(
            i, best, order, costs, risk, ill, in_band, uncertainties, tie_band_rel
        )
        ranking.append(entry)
    return order, ranking


def _verdict(
    i: int,
    best: int | None,
    order: list[int],
    costs: Sequence[float],
    risk: list[float],
    ill: list[bool],
    in_band: list[bool],
    unc: Sequence[GraspUncertainty | None],
    band: float,
) -> str:
    """Why candidate i won or lost, in a few words (the compile summary's last column)."""
    if i not in order:
        return "infeasible"
    assert best is not None
    rel = (costs[i] - costs[best]) / max(abs(costs[best]), 1e-12)
    if i == best:
        if ill[i]:
            return "chosen although ill-posed: no well-posed candidate is feasible"
        cheaper = [k for k in order if in_band[k] and costs[k] < costs[i] and ill[k] == ill[i]]
        if cheaper:
            return (
                f"chosen: best-posed in the {band:.0%} tie band (risk {risk[i]:.2f}; cheaper "
                + ", ".join(f"{k}: {risk[k]:.2f}" for k in cheaper)
                + ")"
            )
        return "chosen: the cheapest"
    if ill[i] and not ill[best]:
        return f"ill-posed: ranked after every well-posed candidate (cost {rel:+.1%})"
    if in_band[i]:
        if risk[i] > risk[best] + 1e-9:
            return f"near-tie ({rel:+.1%}) but riskier: {risk[i]:.2f} vs {risk[best]:.2f}"
        return f"near-tie, as well posed, costlier ({rel:+.1%})"
    return f"cost {rel:+.1%}: outside the {band:.0%} tie band"


def select_grasp(
    reference: ObjectReference,
    grasp_poses: Sequence[np.ndarray],
    T_world_obj0: np.ndarray,
    *,
    object_points_obj: np.ndarray | None = None,
    table_z: float = 0.0,
    occupancy: SceneOccupancy | None = None,
    settings: OptimizerSettings | None = None,
    uncertainties: Sequence[GraspUncertainty | None] | None = None,
    tie_band_rel: float = TIE_BAND_REL,
    search_variants: bool = True,
    check_gripper_fit: bool = False,
    progress: Callable[[int, int, CandidateResult], None] | None = None,
    on_iteration: Callable[[int, int, float, bool], None] | None = None,
    robot: RobotModel | None = None,
) -> Selection:
    """Optimize one trajectory per grasp candidate and rank the feasible ones.

    ``grasp_poses``: (4, 4) world-from-TCP poses at grasp (up to 6); ``T_world_obj0``
    (4, 4) the object at the start; ``object_points_obj`` (K, 3) the object's points in
    its frame (table clearance); ``table_z`` the table plane height, m; ``occupancy`` the
    deployment scene's (:mod:`strep.grounding.occupancy`, the scene-collision term) or
    None; ``uncertainties``
    one ``GraspUncertainty`` (or None) per pose, from grounding. ``search_variants``
    False keeps the old behaviour of rejecting an unreachable pose outright.
    ``check_gripper_fit`` (with ``object_points_obj`` and ``search_variants``; compile
    sets it): the open gripper is checked against the object's own cloud and the
    occupancy at each grasp (:class:`GripperFitter`), a grasp that does not fit is
    turned about its bar or rejected, and each approaches with the widest opening that
    fits (``CandidateResult.gripper_open_m``).
    ``progress`` is called as ``progress(i, n, result)`` after each candidate;
    ``on_iteration`` as ``on_iteration(i, iteration, merit, accepted)`` after each SQP
    iteration of candidate i. ``robot``: the arm (default the Panda).
    """
    settings = settings if settings is not None else OptimizerSettings()
    poses, uncs, T0 = _checked_candidates(grasp_poses, uncertainties, T_world_obj0)
    ctx = OptimizerContext.create(
        reference,
        settings=settings,
        object_points_obj=object_points_obj,
        table_z=table_z,
        occupancy=occupancy,
        panda=robot,
    )
    _warm_occupancy(occupancy)
    fitter = _gripper_fitter(ctx, object_points_obj, T0, occupancy) if check_gripper_fit else None
    coarse = coarse_context(ctx)  # problem.coarse_knots: shared by the candidates

    def one(i: int, step: Callable[[int, float, bool], None] | None = None) -> CandidateResult:
        c0 = time.process_time()
        if not search_variants:
            res = _solve(ctx, coarse, poses[i], T0, i, step)
        else:
            res = _optimize_reachable(ctx, poses[i], T0, uncs[i], i, step, fitter, coarse)
        return dataclasses.replace(res, solve_cpu_s=time.process_time() - c0)

    workers = candidate_workers(settings, len(poses))
    if workers > 1:  # the same results (strep.optimize.parallel); no per-iteration reports
        results = optimize_parallel(one, len(poses), workers, progress)
    else:
        results = _sequential(one, len(poses), progress, on_iteration)
    order, ranking = rank_candidates(
        [r.selection_cost for r in results],
        [r.feasible for r in results],
        uncs,
        tie_band_rel=tie_band_rel,
        limit_margins=[
            joint_margin(ctx.panda, r.q) if r.feasible and r.q is not None else None
            for r in results
        ],
    )
    return Selection(
        candidates=results,
        chosen=order[0] if order else None,
        order=order,
        ranking=ranking,
        tie_band_rel=tie_band_rel,
    )


def _checked_candidates(
    grasp_poses: Sequence[np.ndarray],
    uncertainties: Sequence[GraspUncertainty | None] | None,
    T_world_obj0: np.ndarray,
) -> tuple[list[np.ndarray], list[GraspUncertainty | None], np.ndarray]:
    """(poses, one uncertainty or None per pose, T^d(0)) as float arrays; ValueError
    when there are no poses or more than ``MAX_CANDIDATES``, or one is not a finite pose."""
    poses = [np.asarray(p, dtype=float) for p in grasp_poses]
    if not poses:
        raise ValueError("select_grasp: no grasp candidates")
    if len(poses) > MAX_CANDIDATES:
        raise ValueError(f"select_grasp: {len(poses)} grasp candidates, at most {MAX_CANDIDATES}")
    for i, p in enumerate(poses):
        if p.shape != (4, 4) or not np.all(np.isfinite(p)):
            raise ValueError(f"select_grasp: grasp candidate {i} is not a finite (4, 4) pose")
    uncs: list[GraspUncertainty | None] = (
        list(uncertainties) if uncertainties is not None else [None] * len(poses)
    )
    if len(uncs) != len(poses):
        raise ValueError(
            f"select_grasp: {len(uncs)} uncertainties for {len(poses)} grasp candidates"
        )
    T0 = np.asarray(T_world_obj0, dtype=float)
    if T0.shape != (4, 4) or not np.all(np.isfinite(T0)):
        raise ValueError("select_grasp: T_world_obj0 is not a finite (4, 4) pose")
    return poses, uncs, T0


def _warm_occupancy(occupancy: SceneOccupancy | None) -> None:
    """Compute the occupancy's Lipschitz constant (a cached property every candidate's
    gripper fit and scene term read; 17-27 ms CPU for the bench's scenes) once here,
    before the candidates: not on the first candidate's clock, and inherited by the
    candidates' processes when they fork instead of each computing the same value."""
    if occupancy is not None:
        occupancy.lipschitz  # noqa: B018 -- the cached property computed here


def _gripper_fitter(
    ctx: OptimizerContext,
    object_points_obj: np.ndarray | None,
    T0: np.ndarray,
    occupancy: SceneOccupancy | None,
) -> GripperFitter | None:
    """The open-gripper fit check against the object's cloud placed at ``T0`` (world
    frame) and the occupancy; None without object points."""
    if object_points_obj is None or not len(object_points_obj):
        return None
    pts = np.asarray(object_points_obj, float)
    return GripperFitter(
        ctx.panda, pts @ T0[:3, :3].T + T0[:3, 3], occupancy, ctx.settings.scene_tol_m
    )


def _sequential(
    one: Callable[..., CandidateResult],
    n: int,
    progress: Callable[[int, int, CandidateResult], None] | None,
    on_iteration: Callable[[int, int, float, bool], None] | None,
) -> list[CandidateResult]:
    """``one(i, step)`` for each candidate in order, with per-iteration reports."""
    results: list[CandidateResult] = []
    for i in range(n):
        step = None
        if on_iteration is not None:

            def step(k: int, merit: float, accepted: bool, i: int = i) -> None:
                on_iteration(i, k, merit, accepted)

        results.append(one(i, step))
        if progress is not None:
            progress(i, n, results[-1])
    return results


class GripperFitter:
    """The open-gripper fit check of one deployment (:mod:`strep.optimize.gripper_fit`):
    the robot's gripper, the grasped object's own cloud (world, from the deployment's
    depth) and the scene's occupancy."""

    def __init__(
        self,
        robot: RobotModel,
        own_points_world: np.ndarray,
        occupancy: SceneOccupancy | None,
        scene_tol_m: float,
    ) -> None:
        self.hulls = gripper_hulls(robot)
        self.own = np.asarray(own_points_world, float)
        self.occupancy = occupancy
        self.scene_tol_m = float(scene_tol_m)
        self._searched: dict[tuple[bytes, tuple[float, ...], float], FitSearch] = {}

    def search(self, T_world_tcp: np.ndarray, unc: GraspUncertainty | None) -> FitSearch:
        """Every opening (widest first) until one fits at ``T_world_tcp``; a pose searched
        before with the same openings and tolerance (the chosen pose of a candidate,
        searched before and after its optimization) is answered from the first search."""
        noise = unc.depth_noise_m if unc is not None else 0.0
        T = np.asarray(T_world_tcp, float)
        widths = openings(unc, self.hulls.jaw_max_m)
        own_tol = max(0.001, 2.0 * noise)
        key = (T.tobytes(), tuple(widths), own_tol)
        if key not in self._searched:
            self._searched[key] = best_opening(
                self.hulls,
                T,
                widths,
                self.own,
                self.occupancy,
                own_tol_m=own_tol,
                scene_tol_m=self.scene_tol_m,
            )
        return self._searched[key]

    def accepts(self, unc: GraspUncertainty | None) -> Callable[[np.ndarray], bool]:
        """Does some opening fit at a pose (``search(T, unc).fit is not None``, the hand
        checked first: :func:`strep.optimize.gripper_fit.fits_any`)."""
        noise = unc.depth_noise_m if unc is not None else 0.0
        widths = openings(unc, self.hulls.jaw_max_m)
        own_tol = max(0.001, 2.0 * noise)
        return lambda T: fits_any(
            self.hulls,
            T,
            widths,
            self.own,
            self.occupancy,
            own_tol_m=own_tol,
            scene_tol_m=self.scene_tol_m,
        )


def _with_fit(res: CandidateResult, found: FitSearch, jaw_max_m: float) -> CandidateResult:
    """``res`` with the opening its fit search chose (and why, when not the widest)."""
    fit = found.fit
    if fit is None:
        return res
    notes = list(res.notes)
    if fit.open_m < jaw_max_m - 1e-9:
        notes.append(
            f"the gripper opens to {fit.open_m * 1000:.0f} mm, not {jaw_max_m * 1000:.0f}: "
            + "; ".join(f.describe() for f in found.tried[:-1])
        )
    record = {**fit.as_dict(), "tried": [f.as_dict() for f in found.tried]}
    return dataclasses.replace(res, notes=notes, gripper_open_m=fit.open_m, gripper_fit=record)


def _gripper_rejected(
    ctx: OptimizerContext,
    pose: np.ndarray,
    T0: np.ndarray,
    index: int,
    found: FitSearch,
    unc: GraspUncertainty | None,
    info: dict[str, Any],
    t_start: float,
) -> CandidateResult:
    why = (
        "the open gripper does not fit at the grasp: "
        + "; ".join(f.describe() for f in found.tried)
        + (
            f"; no turn about the gripped bar ({', '.join(f'{t:+.0f}' for t in BAR_TILTS)} deg) "
            "is reachable with margin and fits"
            if is_bar(unc)
            else "; the gripped part is not a bar, so the grasp is not turned"
        )
    )
    return _rejected(
        ctx,
        pose,
        T0,
        index,
        t_start,
        status="gripper_collision",
        why=why,
        variant=info,
        gripper_fit={"fits": False, "tried": [f.as_dict() for f in found.tried]},
    )


def _rejected(
    ctx: OptimizerContext,
    pose: np.ndarray,
    T0: np.ndarray,
    index: int,
    t_start: float,
    *,
    status: Status,
    why: str,
    variant: dict[str, Any],
    **extra: Any,
) -> CandidateResult:
    """A candidate rejected before optimizing (``status``, ``why``): no plan, no cost."""
    return CandidateResult(
        grasp_index=index,
        status=status,
        feasible=False,
        violations=[why],
        iterations=0,
        time_per_iteration_s=0.0,
        solve_time_s=time.perf_counter() - t_start,
        term_costs={},
        selection_cost=float("inf"),
        phase_tracking={},
        q=np.zeros((0, ctx.panda.nq)),
        knot_sample_index=ctx.schedule.sample_index.copy(),
        knot_time_s=ctx.schedule.time_s.copy(),
        T_tcp_obj=grasp_transform(pose, T0),
        T_world_tcp_grasp=pose,
        variant=variant,
        **extra,
    )


def _solve(
    ctx: OptimizerContext,
    coarse: OptimizerContext | None,
    pose: np.ndarray,
    T0: np.ndarray,
    index: int,
    step: Callable[[int, float, bool], None] | None,
    q_grasp: np.ndarray | None = None,
) -> CandidateResult:
    """One candidate's SQP at the grasp ``pose`` (world, (4, 4)): direct, or coarse to
    fine on ``coarse``'s knots (:mod:`strep.optimize.coarse`) when given."""
    if coarse is None:
        return optimize_candidate(
            ctx, pose, T0, grasp_index=index, on_iteration=step, q_grasp=q_grasp
        )
    return optimize_coarse_to_fine(
        ctx, coarse, pose, T0, grasp_index=index, on_iteration=step, q_grasp=q_grasp
    )


def _optimize_reachable(
    ctx: OptimizerContext,
    pose: np.ndarray,
    T0: np.ndarray,
    unc: GraspUncertainty | None,
    index: int,
    step: Callable[[int, float, bool], None] | None,
    fitter: GripperFitter | None = None,
    coarse: OptimizerContext | None = None,
) -> CandidateResult:
    t_start = time.perf_counter()
    found = search_variant(ctx.panda, pose, unc)
    info = found.as_dict()
    if found.pose is None:
        return _rejected(
            ctx,
            pose,
            T0,
            index,
            t_start,
            status="grasp_unreachable",
            why=str(found.reason),
            variant=info,
            notes=list(found.notes),
        )
    res = _optimize_fitting(ctx, pose, found, T0, unc, index, step, fitter, info, t_start, coarse)
    if fitter is not None and res.feasible and res.gripper_open_m is None:
        res = _with_fit(res, fitter.search(res.T_world_tcp_grasp, unc), fitter.hulls.jaw_max_m)
    return res


def _optimize_fitting(
    ctx: OptimizerContext,
    pose: np.ndarray,
    found: Any,
    T0: np.ndarray,
    unc: GraspUncertainty | None,
    index: int,
    step: Callable[[int, float, bool], None] | None,
    fitter: GripperFitter | None,
    info: dict[str, Any],
    t_start: float,
    coarse: OptimizerContext | None = None,
) -> CandidateResult:
    """The candidate at the reachable variant ``found`` (turned about its bar when the
    open gripper does not fit there or it is in the scene at the grasp; the nominal
    ``pose`` again when the variant ends infeasible); ``coarse``: see :func:`_solve`."""
    accept = fitter.accepts(unc) if fitter is not None else None
    if fitter is not None:
        fit = fitter.search(found.pose, unc)
        if fit.fit is None:
            # the open gripper is in the object's own parts or the scene at the grasp
            # itself: no trajectory helps, a turned grasp may
            turned = (
                turn_about_bar(
                    ctx, found.pose, T0, unc, index, step, 0.0, accept=accept, keep=FIT_TURNS
                )
                if ctx.occupancy is not None
                else None
            )
            if turned is None:
                return _gripper_rejected(ctx, found.pose, T0, index, fit, unc, info, t_start)
            tilt = float((turned.variant or {}).get("offset", {}).get("tilt_x_deg", 0.0))
            note = (
                f"grasp turned {tilt:+.0f} deg about the gripped bar (TCP x): at the "
                "nominal pose the open gripper does not fit ("
                + "; ".join(f.describe() for f in fit.tried)
                + ")"
            )
            return dataclasses.replace(turned, notes=[note, *turned.notes[1:]])
    res = _solve(ctx, coarse, found.pose, T0, index, step, found.q)
    s = ctx.settings
    if not res.feasible and ctx.occupancy is not None and s.scene_collision and res.q.shape[0]:
        # in the scene at the grasp itself: no trajectory helps, a turned grasp may
        pen = grasp_penetration(ctx, found.pose, res.q[0], T0)
        if pen > s.scene_tol_m:
            turned = turn_about_bar(ctx, found.pose, T0, unc, index, step, pen, accept=accept)
            if turned is not None:
                return turned
    if found.offset is None and not found.notes:
        return res
    if found.offset is not None and found.nominal.reachable and not res.feasible:
        # the nominal was reachable (without margin): it may still do better
        nominal = _solve(ctx, coarse, pose, T0, index, step, found.nominal.ik.q)
        if nominal.feasible:
            note = (
                f"a variant with joint margin ({found.offset.describe()}) was infeasible; "
                "the nominal pose (no joint margin) is used"
            )
            return dataclasses.replace(nominal, notes=[note, *nominal.notes], variant=info)
    notes = list(found.notes)
    if found.offset is not None:
        notes.insert(
            0,
            f"grasp varied within its uncertainty: {found.offset.describe()} (nominal IK "
            f"{info['nominal_ik_error_mm']:.1f} mm / {info['nominal_ik_error_deg']:.1f} deg off, "
            f"joint margin {info['nominal_joint_margin_rad']:.3f} rad; variant {found.screened} "
            "screened)",
        )
    return dataclasses.replace(res, notes=notes + list(res.notes), variant=info)
