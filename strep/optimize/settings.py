"""Settings of the trajectory optimizer (paper Sec. III.E) with documented units, by part.

Every weight multiplies a squared residual, so its unit is ``[cost] / [residual unit]^2``.
The cost itself is dimensionless. The defaults are chosen so that 1 mm of position error
in a ``retain_video`` phase costs about as much as 0.3 deg of axis misalignment, and so
that the smoothness regularisers move a feasible tracking solution by well under 0.1 mm.

Parts: ``terms`` (one section per term: its weight, margins and violation tolerance),
``limits`` (hard joint/velocity limits, time scaling), ``problem`` (knots, object points,
initial guess, workers), ``sqp`` (the loop), ``qp`` (one step's solve) and ``tolerances``
(tracking feasibility). The flat keys of earlier versions (``lambda_p``, ``w_table``,
``osqp_eps_abs``, ... :data:`FLAT_KEYS`) are still accepted as input and readable as
attributes; an unknown key is an error naming it.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

TermKind = Literal["cost", "constraint"]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _near_m(what: str) -> Any:
    """The ``near_m`` field of a hinge term's settings; ``what`` names its rows."""
    return Field(
        0.0,
        ge=0,
        description=f"Near-contact rows: {what} within this of its bound (not yet active) "
        "also enter the SQP's QP as linear inequalities gap + J dq <= near_step_m (at most "
        "near_slots per knot, the closest first; the cost is unchanged), so a step cannot "
        "run into contact the model did not hold, m; 0: off.",
    )


#: The ``near_slots`` and ``near_step_m`` fields of a hinge term's settings.
_NEAR_SLOTS: Any = Field(
    4, ge=1, description="Near-contact rows per knot in the QP (the closest), when near_m > 0."
)
_NEAR_STEP_M: Any = Field(
    0.002, ge=0, description="How far one SQP step may move a near-contact row past its bound, m."
)


class PositionSettings(_Section):
    """E_pos: object position tracking (paper Sec. III.E)."""

    lambda_p: float = Field(
        1.0e4, gt=0, description="lambda_p of E_pos, [cost]/[m^2] (times lambda_m per phase)."
    )


class OrientationSettings(_Section):
    """E_ori: object orientation terms per phase policy."""

    lambda_o: float = Field(1.0, ge=0, description="lambda_o of E_ori, dimensionless multiplier.")
    beta_A: float = Field(
        300.0, ge=0, description="beta_A of e_A = ||R_O e - v||^2, [cost] per unit e_A (~rad^2)."
    )
    beta_R: float = Field(
        30.0,
        ge=0,
        description="beta_R: fixed_from_video residual preference on e_F, [cost] per unit e_F.",
    )
    beta_F: float = Field(
        300.0,
        ge=0,
        description="beta_F of e_F = ||R_O - R_hat||_F^2 (~2 rad^2 at small angles), [cost].",
    )
    beta_free: float = Field(
        0.0,
        ge=0,
        description=(
            "free retain_video phases: a weak e_F toward the reference orientation, [cost] "
            "per unit e_F (0: off). It decides the rotation the position term leaves open "
            "(else the smoothness regulariser does, and the tracked point, the visible "
            "centroid, is not the body's centre). 0.1 releases the bench's apples within "
            "1 deg of the video's orientation (settle median 19.2 -> 7.6 mm) at about 2x "
            "the SQP iterations: docs/optimizer.md, 'Free orientation'"
        ),
    )


class GraspSettings(_Section):
    """The grasp term: q(0) realises the grasp pose."""

    kind: TermKind = Field(
        "constraint",
        description="q(0) realises the grasp pose: 'constraint' (linearised equality) or "
        "'cost' (stiff penalty with grasp_weight).",
    )
    weight: float = Field(
        1.0e7,
        gt=0,
        description="Stiffness of the grasp term when grasp_kind='cost', [cost]/[m^2] "
        "(rotation rows: [cost] per unit Frobenius^2).",
    )
    tol_pos_m: float = Field(1e-4, gt=0, description="Grasp realised within this, m.")
    tol_rot_rad: float = Field(1e-3, gt=0, description="Grasp realised within this, rad.")


class SmoothnessSettings(_Section):
    """E_robot's quadratic regularisers on joint velocity and acceleration."""

    w_velocity: float = Field(
        1.0e-3,
        ge=0,
        description="Smoothness: w * sum_t ||(q_{t+1}-q_t)/dt||^2 dt, [cost]/[(rad/s)^2 s].",
    )
    w_acceleration: float = Field(
        1.0e-5,
        ge=0,
        description="Acceleration regularisation: w * sum_t ||qdd_t||^2 dt, "
        "[cost]/[(rad/s^2)^2 s].",
    )


class JerkSettings(_Section):
    """E_jerk: a quadratic regulariser on the joint jerk (couples 4 consecutive knots)."""

    weight: float = Field(
        0.0,
        ge=0,
        description="w * sum_t ||qddd_t||^2 dt over the knots' third differences, "
        "[cost]/[(rad/s^3)^2 s]; 0 = off.",
    )


class JointCentringSettings(_Section):
    """E_margin: a soft preference for joint margins (hinge near each joint limit)."""

    weight: float = Field(
        0.0,
        ge=0,
        description="w * sum_t,j max(0, margin - (q_j - lower_j), margin - (upper_j - q_j))^2, "
        "[cost]/[rad^2]; 0 = off (measured: 1 keeps joint 7 0.2 rad from its limits in the "
        "bench but costs a microwave trial its retreat clearance, docs/optimizer.md).",
    )
    margin_rad: float = Field(
        0.2, ge=0, description="Joints this far or farther from both limits cost nothing, rad."
    )


class SelfCollisionSettings(_Section):
    """The self-collision hinge on the sphere model."""

    enabled: bool = Field(True, description="Enable the self-collision term.")
    weight: float = Field(
        1.0e5,
        ge=0,
        description="Self-collision hinge: w * max(0, d_safe - d)^2 over sphere pairs, "
        "[cost]/[m^2].",
    )
    margin_m: float = Field(
        0.01, ge=0, description="d_safe: wanted clearance between link spheres, m."
    )
    tol_m: float = Field(
        0.005, ge=0, description="Reported as violated when spheres overlap by more, m."
    )
    near_m: float = _near_m("a sphere pair")
    near_slots: int = _NEAR_SLOTS
    near_step_m: float = _NEAR_STEP_M


class TableSettings(_Section):
    """The table-plane hinge for link spheres and held-object points."""

    weight: float = Field(
        1.0e5,
        ge=0,
        description="Table hinge: w * max(0, z_min - z)^2 for link spheres and held-object "
        "points, [cost]/[m^2].",
    )
    margin_m: float = Field(
        0.01, ge=0, description="Link spheres (except base links) stay this far above table_z, m."
    )
    contact_allowance_m: float = Field(
        0.005,
        ge=0,
        description="Where the reference puts the object on the table (its lowest point "
        "within contact_detect_m of table_z), object points may go this far below, m.",
    )
    contact_detect_m: float = Field(
        0.01, ge=0, description="Reference object this close to table_z counts as contact, m."
    )
    tol_m: float = Field(
        0.003, ge=0, description="Reported as violated when below the bound by more, m."
    )
    near_m: float = _near_m("a link sphere or held point")
    near_slots: int = _NEAR_SLOTS
    near_step_m: float = _NEAR_STEP_M


class SceneSettings(_Section):
    """The scene-collision hinge against the deployment scene's occupancy."""

    enabled: bool = Field(
        True,
        description="Enable the scene-collision term (link spheres and held object against "
        "the deployment scene's occupancy from depth, strep.optimize.scene_collision); "
        "used when compile grounds an occupancy.",
    )
    weight: float = Field(
        1.0e5,
        ge=0,
        description="Scene hinge: w * max(0, bound - phi)^2 for link spheres and held-object "
        "points, phi the occupancy's signed distance, [cost]/[m^2].",
    )
    margin_m: float = Field(
        0.01,
        ge=0,
        description="Arm link spheres (panda_link2..6) keep this clearance from the scene's "
        "occupancy, m.",
    )
    surface_margin_m: float = Field(
        0.005,
        ge=0,
        description="Points on the wrist's, hand's and fingers' collision geometry keep this "
        "clearance from the scene's occupancy, m.",
    )
    object_margin_m: float = Field(
        0.005, ge=0, description="Held-object points keep this clearance from the scene, m."
    )
    grasp_exempt_m: float = Field(
        0.03,
        ge=0,
        description="The finger spheres are not checked at knots where the reference TCP is "
        "within this of the grasp position (they close on the grasped part), m.",
    )
    contact_detect_m: float = Field(
        0.01,
        ge=0,
        description="Held points this close to the scene at the grasp are in contact with "
        "their support or fixture (not checked); where the reference puts one of the "
        "object's bottom points (this close to its lowest) this close to the scene, it may "
        "go contact_allowance_m into it, m.",
    )
    tol_m: float = Field(
        0.005,
        ge=0,
        description="Reported as violated when a sphere or held point is deeper in the "
        "scene than its bound by more, m.",
    )
    exact_near: bool = Field(
        True,
        description="Near the surface, use the exact distance to the occupancy's points "
        "(minus exact_margin_m) instead of the conservative voxel field, which reads 1-2 cm "
        "short there (strep.optimize.scene_distance); far away the voxel field stays.",
    )
    exact_margin_m: float = Field(
        0.003,
        ge=0,
        description="The exact near-surface distance is lowered by this sensor margin (the "
        "surface between two neighbouring depth samples can be nearer than either), m.",
    )
    near_m: float = _near_m("a robot element or held point")
    near_slots: int = _NEAR_SLOTS
    near_step_m: float = _NEAR_STEP_M


class LimitSettings(_Section):
    """The robot's hard limits and the knot timing that respects them."""

    velocity_limit_fraction: float = Field(
        0.95, gt=0, le=1, description="Hard |q_{t+1}-q_t| <= fraction * v_max * dt."
    )
    auto_time_scale: bool = Field(
        True,
        description="If the IK initial guess needs more than the velocity limits, slow the "
        "knot timing by the needed factor (reported as time_scale in the result).",
    )
    time_scale_margin: float = Field(
        1.25,
        ge=1.0,
        description="Automatic time scaling slows the knots by this factor beyond the "
        "minimum the guess needs, so the optimizer keeps headroom under the limits.",
    )
    joint_limit_margin_rad: float = Field(
        0.0, ge=0, description="Hard joint bounds shrunk by this margin, rad."
    )


class ProblemSettings(_Section):
    """Knots, held-object points, the initial guess and the candidate workers."""

    max_knots: int = Field(
        100, ge=2, description="At most this many knots T, spread evenly over the reference."
    )
    max_object_points: int = Field(
        48, ge=0, description="Held-object points kept (farthest-point subsample)."
    )
    guess_stride: int = Field(
        0,
        ge=0,
        description="Initial guess: IK at every k-th knot, joint-space interpolation "
        "between (0 = automatic, about 34 IK solves per trajectory).",
    )
    guess_free_axis: bool = Field(
        False,
        description="Initial guess: at the knots of an aligned or anti-aligned "
        "axis_constrained phase, IK of the held object up to its rotation about the axis "
        "(a 5D target) instead of the TCP pose the chained orientation fixes (off by "
        "default: the same SQP iterations summed over the replayed quick bench, "
        "docs/optimizer.md).",
    )
    coarse_knots: int = Field(
        0,
        ge=0,
        description="Coarse-to-fine solve: each candidate is first optimized on at most "
        "this many knots (>= 2), and the fine SQP starts from that "
        "solution interpolated to the fine knots (strep.optimize.coarse; grasps turned "
        "about their bar take the direct solve; 0 = off, the direct solve).",
    )
    coarse_min_missed: int = Field(
        0,
        ge=0,
        description="Coarse-to-fine solve only for a candidate whose initial guess's IK "
        "missed its target at at least this many knots (the others: the direct solve, bit "
        "for bit; 0 = every candidate).",
    )
    coarse_tol_cost_rel: float = Field(
        0.0,
        ge=0,
        description="Coarse-to-fine solve: the coarse SQP stops at this relative merit "
        "decrease (0 = the fine SQP's sqp.tol_cost_rel).",
    )
    candidate_workers: int = Field(
        0,
        ge=0,
        le=64,
        description="Processes optimizing the grasp candidates: 0 = one per core (not "
        "inside a batch/bench worker), 1 = sequential, N = at most N; the results are the "
        "same bit for bit (strep.optimize.parallel).",
    )

    @field_validator("coarse_knots")
    @classmethod
    def _coarse_knots_off_or_two(cls, v: int) -> int:
        """0 (off) or at least 2, like ``max_knots``: a schedule has 2 knots or more."""
        if v == 1:
            raise ValueError(
                "coarse_knots must be 0 (off) or at least 2 (knots of the coarse solve)"
            )
        return v


class SqpSettings(_Section):
    """The sequential-QP loop: iterations, stopping, damping, trust box, merit."""

    max_iterations: int = Field(30, ge=1, description="SQP iterations at most.")
    tol_step_rad: float = Field(
        1e-5, gt=0, description="Stop when max |dq| of an accepted step is below, rad."
    )
    tol_cost_rel: float = Field(
        1e-3, gt=0, description="Stop when the relative merit decrease is below this."
    )
    tol_cost_abs: float = Field(
        1e-5,
        gt=0,
        description="Stop when the merit decreases by less than this, [cost] (1e-5 ~ the "
        "cost of 0.03 mm of retain_video position error).",
    )
    tol_violation: float = Field(
        1e-4,
        gt=0,
        description="The merit tests above stop the loop only when the iterate's l1 "
        "constraint violation (grasp rows [m, rad] and velocity rows [rad] summed) is "
        "at most this.",
    )
    stall_cost_rel: float = Field(
        1e-2,
        ge=0,
        description="A step that lowers the merit by less than this (relative) counts as "
        "slow; see stall_iterations.",
    )
    converge_min_ratio: float = Field(
        0.0,
        ge=0.0,
        le=1.0,
        description="The merit-decrease tests (tol_cost_rel, tol_cost_abs) stop the loop only "
        "on an accepted step whose gain ratio (actual over predicted decrease) is at least "
        "this: a small decrease from a step the model mispredicted is not convergence "
        "(0 = any accepted step, the default).",
    )
    stall_iterations: int = Field(
        0,
        ge=0,
        description="Stop (converged) after this many accepted slow steps in a row, each "
        "at an iterate within tol_violation (a rejected step does not break the run; "
        "0 = off, the default: at 2 it saved 6 % of the bench's SQP iterations and "
        "covered one wiping mark point fewer, docs/optimizer.md).",
    )
    damping_init: float = Field(
        1e-2, ge=0, description="Initial Levenberg-Marquardt damping mu, [cost]/[rad^2]."
    )
    damping_min: float = Field(1e-6, ge=0, description="Lower bound of mu.")
    damping_max: float = Field(1e8, gt=0, description="Give up when mu exceeds this.")
    max_step_rad: float = Field(
        0.5, gt=0, description="Trust-region box |dq| <= this per joint and knot, rad."
    )
    box_violation_max: float = Field(
        1e-9,
        gt=0,
        description="The trust box max_step_rad holds a QP step only at an iterate whose "
        "l1 constraint violation (grasp rows [m, rad], velocity rows [rad]) is at most "
        "this (above it only the damping limits the step, so the box cannot make the "
        "linearised constraints infeasible).",
    )
    soc_passes: int = Field(
        2,
        ge=0,
        description="Second-order corrections of a trial point that raises the merit, at "
        "most (each a per-knot Gauss-Newton projection and one evaluation; 0 = none).",
    )
    reject_growth_cap: float = Field(
        1.0,
        ge=1.0,
        description="A rejected step multiplies the damping by 8 * min(max(-ratio, 1), "
        "this), ratio the gain ratio (1 = always x8, the default; 8 measured: 5 % fewer "
        "SQP iterations on the replayed quick bench, the bundled bottle's slow candidate "
        "17 -> 29, docs/optimizer.md).",
    )
    contact_box: float = Field(
        0.0,
        ge=0.0,
        le=1.0,
        description="Per-knot trust box after a step rejected at new contacts: at the "
        "knots (and contact_box_spread neighbours) where a hinge term's cost (scene, table, "
        "self-collision) rose at the trial point, the next QP's box |dq| is this fraction "
        "of the rejected step's there; doubled back toward max_step_rad at each accepted "
        "step (0 = off, the default; docs/optimizer.md).",
    )
    contact_box_spread: int = Field(
        2,
        ge=0,
        description="Neighbouring knots each side that share a knot's contact box (0 = "
        "the knots of new contacts only).",
    )
    contact_box_regrow: float = Field(
        2.0,
        ge=1.0,
        description="The per-knot box's growth factor at each accepted step (up to "
        "max_step_rad, where the per-knot box ends; 1 = it stays).",
    )
    contact_box_growth: float = Field(
        8.0,
        ge=1.0,
        description="The damping's growth factor after a step rejected at new contacts "
        "while contact_box is on and the trust box held that step (instead of the usual x8, "
        "or x8 min(-gain, reject_growth_cap)).",
    )
    merit_penalty: float = Field(
        1.0,
        gt=0,
        description="Initial l1 merit weight rho on hard-constraint violations, [cost]/[unit]; "
        "raised to twice the largest constraint multiplier as the SQP runs.",
    )


class QpSettings(_Section):
    """The QP solve of one SQP step (strep.optimize.qp)."""

    direct_first: bool = Field(
        True,
        description="Try the exact equality-constrained solve (sparse LDL') before OSQP; "
        "OSQP runs only when a bound, velocity limit or trust box would be violated.",
    )
    active_set_rounds: int = Field(
        20,
        ge=0,
        description="Active-set rounds of the direct solve before falling back to the "
        "solver below (0 = the equality-only check), warm-started from the previous "
        "QP's active rows; its solution is exact (KKT checked), OSQP's is not.",
    )
    active_set_max_rows: int = Field(
        100,
        ge=1,
        description="The active-set rounds give up (to the solver below) when more rows "
        "than this would be active (each round solves a dense system of that size).",
    )
    dual_iterations: int = Field(
        0,
        ge=0,
        description="When the active-set rounds give up: iterations (rows added or "
        "dropped) of Goldfarb and Idnani's dual active-set method on the same "
        "factorisation before the solver below (0 = none, the default; 400 solved every "
        "QP that went to OSQP in the bench); its solution is exact too.",
    )
    solver: Literal["osqp", "piqp", "osqp+piqp"] = Field(
        "osqp",
        description="QP solver when the direct solve does not apply (a bound, velocity "
        "limit or trust box active): osqp (ADMM), piqp (proximal interior point), or "
        "osqp+piqp (OSQP capped at 200 iterations, PIQP for the QPs it does not finish); "
        "tolerances and iteration cap from osqp_eps_abs, osqp_eps_rel, osqp_max_iter.",
    )
    eps_abs: float = Field(1e-4, gt=0, description="OSQP absolute tolerance.")
    eps_rel: float = Field(1e-4, gt=0, description="OSQP relative tolerance.")
    max_iter: int = Field(2000, ge=10, description="OSQP iterations per QP at most.")


class ToleranceSettings(_Section):
    """Feasibility of the tracking: above these a retained phase is a violation."""

    tracking_pos_m: float = Field(
        0.02,
        gt=0,
        description="retain_video position error above this (max over knots) is a violation, m.",
    )
    tracking_axis_deg: float = Field(
        5.0, gt=0, description="axis_constrained axis error above this is a violation, deg."
    )
    tracking_full_deg: float = Field(
        10.0, gt=0, description="full_tracking rotation error above this is a violation, deg."
    )


class TermSettings(_Section):
    """One section per built-in term (its weight, margins and violation tolerance)."""

    position: PositionSettings = Field(default_factory=PositionSettings)
    orientation: OrientationSettings = Field(default_factory=OrientationSettings)
    grasp: GraspSettings = Field(default_factory=GraspSettings)
    smoothness: SmoothnessSettings = Field(default_factory=SmoothnessSettings)
    jerk: JerkSettings = Field(default_factory=JerkSettings)
    joint_centring: JointCentringSettings = Field(default_factory=JointCentringSettings)
    self_collision: SelfCollisionSettings = Field(default_factory=SelfCollisionSettings)
    table: TableSettings = Field(default_factory=TableSettings)
    scene: SceneSettings = Field(default_factory=SceneSettings)


#: The flat keys of earlier versions and where each lives now.
FLAT_KEYS: dict[str, tuple[str, ...]] = {
    "lambda_p": ("terms", "position", "lambda_p"),
    "lambda_o": ("terms", "orientation", "lambda_o"),
    "beta_A": ("terms", "orientation", "beta_A"),
    "beta_R": ("terms", "orientation", "beta_R"),
    "beta_F": ("terms", "orientation", "beta_F"),
    "grasp_kind": ("terms", "grasp", "kind"),
    "grasp_weight": ("terms", "grasp", "weight"),
    "grasp_tol_pos_m": ("terms", "grasp", "tol_pos_m"),
    "grasp_tol_rot_rad": ("terms", "grasp", "tol_rot_rad"),
    "w_velocity": ("terms", "smoothness", "w_velocity"),
    "w_acceleration": ("terms", "smoothness", "w_acceleration"),
    "self_collision": ("terms", "self_collision", "enabled"),
    "w_self_collision": ("terms", "self_collision", "weight"),
    "self_collision_margin_m": ("terms", "self_collision", "margin_m"),
    "self_collision_tol_m": ("terms", "self_collision", "tol_m"),
    "w_table": ("terms", "table", "weight"),
    "table_margin_m": ("terms", "table", "margin_m"),
    "contact_allowance_m": ("terms", "table", "contact_allowance_m"),
    "contact_detect_m": ("terms", "table", "contact_detect_m"),
    "table_tol_m": ("terms", "table", "tol_m"),
    "scene_collision": ("terms", "scene", "enabled"),
    "w_scene": ("terms", "scene", "weight"),
    "scene_margin_m": ("terms", "scene", "margin_m"),
    "scene_surface_margin_m": ("terms", "scene", "surface_margin_m"),
    "scene_object_margin_m": ("terms", "scene", "object_margin_m"),
    "scene_grasp_exempt_m": ("terms", "scene", "grasp_exempt_m"),
    "scene_contact_detect_m": ("terms", "scene", "contact_detect_m"),
    "scene_tol_m": ("terms", "scene", "tol_m"),
    "scene_exact_near": ("terms", "scene", "exact_near"),
    "scene_exact_margin_m": ("terms", "scene", "exact_margin_m"),
    "velocity_limit_fraction": ("limits", "velocity_limit_fraction"),
    "auto_time_scale": ("limits", "auto_time_scale"),
    "time_scale_margin": ("limits", "time_scale_margin"),
    "joint_limit_margin_rad": ("limits", "joint_limit_margin_rad"),
    "max_knots": ("problem", "max_knots"),
    "max_object_points": ("problem", "max_object_points"),
    "guess_stride": ("problem", "guess_stride"),
    "candidate_workers": ("problem", "candidate_workers"),
    "max_iterations": ("sqp", "max_iterations"),
    "tol_step_rad": ("sqp", "tol_step_rad"),
    "tol_cost_rel": ("sqp", "tol_cost_rel"),
    "tol_cost_abs": ("sqp", "tol_cost_abs"),
    "damping_init": ("sqp", "damping_init"),
    "damping_min": ("sqp", "damping_min"),
    "damping_max": ("sqp", "damping_max"),
    "max_step_rad": ("sqp", "max_step_rad"),
    "merit_penalty": ("sqp", "merit_penalty"),
    "qp_direct_first": ("qp", "direct_first"),
    "qp_active_set_rounds": ("qp", "active_set_rounds"),
    "qp_solver": ("qp", "solver"),
    "osqp_eps_abs": ("qp", "eps_abs"),
    "osqp_eps_rel": ("qp", "eps_rel"),
    "osqp_max_iter": ("qp", "max_iter"),
    "tracking_tol_pos_m": ("tolerances", "tracking_pos_m"),
    "tracking_tol_axis_deg": ("tolerances", "tracking_axis_deg"),
    "tracking_tol_full_deg": ("tolerances", "tracking_full_deg"),
}


class OptimizerSettings(BaseModel):
    """Weights, limits and solver options of the sequential-QP trajectory optimizer, by part.

    Input may use the grouped form (``{"terms": {"table": {"weight": 1e4}}}``) or the
    flat keys of :data:`FLAT_KEYS` (``{"w_table": 1e4}``), not both for one setting.
    ``settings.lambda_p`` reads a flat key (prefer ``settings.terms.position.lambda_p``).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    terms: TermSettings = Field(default_factory=TermSettings)
    limits: LimitSettings = Field(default_factory=LimitSettings)
    problem: ProblemSettings = Field(default_factory=ProblemSettings)
    sqp: SqpSettings = Field(default_factory=SqpSettings)
    qp: QpSettings = Field(default_factory=QpSettings)
    tolerances: ToleranceSettings = Field(default_factory=ToleranceSettings)

    @model_validator(mode="before")
    @classmethod
    def _flat_keys(cls, data: Any) -> Any:
        """Move flat keys to their part; name unknown keys (with the closest known one)."""
        if not isinstance(data, Mapping):
            return data
        return nest_settings(data)

    def __getattr__(self, name: str) -> Any:
        path = FLAT_KEYS.get(name)
        if path is None:
            return BaseModel.__getattr__(self, name)  # type: ignore[attr-defined]
        value: Any = self
        for part in path:
            value = getattr(value, part)
        return value

    def updated(self, **overrides: Any) -> OptimizerSettings:
        """A validated copy with ``overrides`` (flat keys or parts) applied."""
        merged = self.model_dump()
        for key, value in nest_settings(overrides).items():
            merged[key] = _merge(merged.get(key), value)
        return OptimizerSettings.model_validate(merged)


def _merge(base: Any, new: Any) -> Any:
    if isinstance(base, dict) and isinstance(new, Mapping):
        out = dict(base)
        for k, v in new.items():
            out[k] = _merge(base.get(k), v)
        return out
    return new


def nest_settings(data: Mapping[str, Any]) -> dict[str, Any]:
    """Optimizer settings input with its flat keys moved to their part.

    Raises ValueError naming an unknown top-level key (and the closest known one) or a
    setting given both flat and grouped.
    """
    parts = set(OptimizerSettings.model_fields)
    out: dict[str, Any] = {}
    for key, value in data.items():
        if key in parts:
            out[key] = value.model_dump() if isinstance(value, BaseModel) else value
        elif key not in FLAT_KEYS:
            known = sorted(parts | set(FLAT_KEYS))
            close = difflib.get_close_matches(str(key), known, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ValueError(
                f"unknown optimizer setting {key!r}{hint}; parts: {', '.join(sorted(parts))}; "
                "flat keys: see strep.optimize.settings.FLAT_KEYS"
            )
    for key, value in data.items():
        if key in parts:
            continue
        *path, leaf = FLAT_KEYS[str(key)]
        node = out
        for p in path:
            child = node.get(p, {})
            if not isinstance(child, Mapping):
                break
            node[p] = child = dict(child)
            node = child
        if leaf in node:
            raise ValueError(
                f"optimizer setting {key!r} given twice: flat and as {'.'.join((*path, leaf))}"
            )
        node[leaf] = value
    return out
