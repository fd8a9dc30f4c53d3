"""The complete plan around the optimizer's task motion (plan stage, after ``optimize``).

Given the chosen candidate's joint knots ``q`` (T, nj) (``q[0]`` realises the grasp,
``q[-1]`` is the configuration at release), their demonstrated times and the TCP-from-
object transform of the grasp, :func:`assemble_plan` builds, in order:

1. ``to_pregrasp`` — start configuration (the robot's ready pose by default) to the pre-grasp, a
   joint-space minimum-jerk move; the pre-grasp is the grasp pose moved
   ``pregrasp_offset_m`` back along the TCP's -z (approach) axis, solved by IK seeded
   from ``q[0]``;
2. ``approach`` — a straight TCP line along +z to the grasp, through IK waypoints
   solved backwards from ``q[0]`` (so the line ends exactly at the optimizer's grasp
   configuration), gripper open;
3. ``close`` — a dwell while the gripper closes (command ``grasp_command_m``);
4. ``task`` — the task motion, re-timed within the limits (``strep.plan.timing``);
5. ``release`` — a dwell while the gripper opens;
6. ``retreat`` — a straight TCP line ``retreat_offset_m`` back along TCP -z;
7. ``to_ready`` — optionally back to the start configuration.

When a full-length line (2 or 6) is out of reach, shorter ones are tried, and for the
retreat a lift along world +z; when no straight retreat line is reachable at all (a wrist
joint at its limit at release makes every fixed-orientation line infeasible), the retreat
falls back to a joint-space move that clears the scene (:func:`joint_space_retreat`):
the TCP rises by the retreat offset, free to turn about its approach axis and to tilt a
little, and the move is accepted only if it only rises and stays inside a 45 deg cone
above the release point. ``Plan.lines`` records what was used.

Every segment is sampled at the control rate; segment durations are rounded up to whole
control periods so each event falls on a sample. Per-sample labels follow SPEC section
7: ``phase`` is the skill phase index during the task motion, -1 during approach and
grasp closing, -2 during release and retreat. Frames: world = the robot's base
(``panda_link0`` on the Panda); TCP = the robot description's (``panda_hand_tcp``); the
gripper opening, jerk limits and ready pose are the description's; units metres,
radians, seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy.spatial.transform import Rotation, Slerp

from strep.errors import StrepError, StrepInputError
from strep.optimize.ik import solve_ik
from strep.optimize.robot import JERK_LIMITS, RobotModel, tcp_pose
from strep.plan.timing import (
    Hold,
    RestToRest,
    RetimingReport,
    Segment,
    TaskSpline,
    rest_to_rest,
    retime_knots,
    round_up,
)
from strep.transfer.reference import ObjectReference

#: Per-sample phase labels outside the task motion (SPEC section 7).
PHASE_APPROACH = -1
PHASE_RELEASE = -2


class PlanSettings(BaseModel):
    """Settings of the complete plan and its timing (recorded in ``plan.json``)."""

    model_config = ConfigDict(extra="forbid")

    rate_hz: float = Field(100.0, gt=0.0, le=10000.0, description="control rate, Hz")
    q_start: list[float] | None = Field(
        None, description="start configuration (one value per arm joint); default the ready pose"
    )
    return_to_start: bool = Field(True, description="end the plan back at the start config")
    pregrasp_offset_m: float = Field(0.10, ge=0.0, description="pre-grasp back along TCP -z")
    retreat_offset_m: float = Field(0.10, ge=0.0, description="retreat back along TCP -z")
    approach_waypoints: int = Field(11, ge=2, description="IK waypoints on approach/retreat")
    max_tcp_speed_mps: float = Field(0.25, gt=0.0, description="TCP speed cap on the lines")
    gripper_open_m: float | None = Field(
        None, ge=0.0, le=0.3, description="open command, m; default the robot's jaw_max_m"
    )
    grasp_command_m: float = Field(
        0.0, ge=0.0, le=0.3, description="closing command (0 = force grasp)"
    )

    def for_robot(self, robot: RobotModel) -> PlanSettings:
        """These settings with the robot's defaults filled in, checked against its gripper
        and joint count (exit 2 naming the field)."""
        jaw = robot.gripper_max_opening
        open_m = self.gripper_open_m if self.gripper_open_m is not None else jaw
        for name, value in (("gripper_open_m", open_m), ("grasp_command_m", self.grasp_command_m)):
            if value > jaw + 1e-12:
                raise StrepInputError(
                    f"plan.{name}: {value} m is beyond the {robot.name} gripper's {jaw} m jaws"
                )
        if self.q_start is not None and len(self.q_start) != robot.nq:
            raise StrepInputError(
                f"plan.q_start: {len(self.q_start)} values for the {robot.nq} joints of "
                f"{robot.name}"
            )
        return (
            self
            if self.gripper_open_m == open_m
            else self.model_copy(update={"gripper_open_m": open_m})
        )

    close_dwell_s: float = Field(0.5, ge=0.0, description="dwell while the gripper closes")
    release_dwell_s: float = Field(0.5, ge=0.0, description="dwell while the gripper opens")
    velocity_scale: float = Field(0.9, gt=0.0, le=1.0, description="fraction of v_max used")
    acceleration_scale: float = Field(0.9, gt=0.0, le=1.0, description="fraction of a_max used")
    max_waypoint_jump_rad: float = Field(
        0.25, gt=0.0, description="largest joint change between line IK waypoints"
    )
    line_fallback_fractions: list[float] = Field(
        default_factory=lambda: [1.0, 0.5, 0.2],
        min_length=1,
        description="approach/retreat lengths tried, as fractions of the offset, in order",
    )
    retreat_fallback_world_up: bool = Field(
        True, description="if no TCP -z retreat is reachable, retreat straight up instead"
    )
    retreat_fallback_joint_space: bool = Field(
        True,
        description="if no straight retreat line is reachable, a joint-space retreat "
        "that rises by the retreat offset inside a 45 deg cone (the task is complete)",
    )


class ApproachInfeasible(StrepError):
    """The approach or retreat line of a candidate has no continuous IK solution."""

    exit_code = 1


class RetreatInfeasible(ApproachInfeasible):
    """The task motion is complete, but no retreat (straight or joint-space) clears it."""


@dataclass(frozen=True)
class TaskMotion:
    """The optimizer's result for the chosen grasp, as the plan needs it.

    ``q`` (T, nj) joint knots, radians; ``knot_time_s`` (T,) demonstrated times of the
    knots, seconds; ``knot_sample_index`` (T,) the reference sample of each knot;
    ``T_tcp_obj`` (4, 4) the object in the TCP frame while grasped.
    """

    q: np.ndarray
    knot_time_s: np.ndarray
    knot_sample_index: np.ndarray
    T_tcp_obj: np.ndarray

    @classmethod
    def from_candidate(cls, candidate: Any) -> TaskMotion:
        """Adapter from ``strep.optimize.select.CandidateResult`` (duck-typed)."""
        return cls(
            q=np.asarray(candidate.q, dtype=float),
            knot_time_s=np.asarray(candidate.knot_time_s, dtype=float),
            knot_sample_index=np.asarray(candidate.knot_sample_index, dtype=int),
            T_tcp_obj=np.asarray(candidate.T_tcp_obj, dtype=float),
        )


@dataclass(frozen=True)
class Event:
    """A named instant of the plan: ``time_s`` on the plan clock and its sample index."""

    name: str
    time_s: float
    index: int

    def as_dict(self) -> dict[str, object]:
        return {"name": self.name, "time_s": round(self.time_s, 9), "index": self.index}


@dataclass(frozen=True)
class LimitUsage:
    """Largest fraction of each limit used over the samples (1.0 = at the limit).

    ``position`` is the largest |q - mid| / half-range; ``velocity`` and
    ``acceleration`` the largest |dq| / v_max and |ddq| / a_max (exact derivatives of
    the timed segments at the samples); ``*_joint`` the joint (1-based) where it occurs.
    ``jerk`` is the largest |ddq(k+1) - ddq(k)| / dt over the control period divided by
    the data-sheet jerk limit — reported only (``within`` does not include it).
    """

    position: float
    velocity: float
    acceleration: float
    position_joint: int
    velocity_joint: int
    acceleration_joint: int
    within: bool
    jerk: float = 0.0

    def as_dict(self) -> dict[str, object]:
        return {
            "position_ratio": self.position,
            "velocity_ratio": self.velocity,
            "acceleration_ratio": self.acceleration,
            "position_joint": self.position_joint,
            "velocity_joint": self.velocity_joint,
            "acceleration_joint": self.acceleration_joint,
            "within_limits": self.within,
            "jerk_ratio": self.jerk,
        }


@dataclass(frozen=True)
class Plan:
    """The complete, time-parameterised plan sampled at ``rate_hz`` (M samples).

    ``t`` (M,) s; ``q``, ``qd``, ``qdd`` (M, nj); ``gripper`` (M,) commanded opening, m;
    ``tcp`` (M, 4, 4) world-from-TCP by forward kinematics; ``object_reference`` (M, 4, 4)
    the reference on the plan clock (the initial object pose before the task motion, the
    final reference pose after it); ``object_achieved`` (M, 4, 4) FK composed with
    ``T_tcp_obj`` while grasped, the resting pose otherwise; ``phase`` (M,) int;
    ``grasp`` (4, 4) TCP pose at grasp; ``grasp_index`` / ``release_index`` the samples
    where the gripper command closes / opens.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    gripper: np.ndarray
    tcp: np.ndarray
    object_reference: np.ndarray
    object_achieved: np.ndarray
    phase: np.ndarray
    grasp: np.ndarray
    grasp_index: int
    release_index: int
    rate_hz: float
    events: list[Event]
    segments: list[dict[str, object]]
    retiming: RetimingReport
    limits: LimitUsage
    lines: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return float(self.t[-1])


# --------------------------------------------------------------------------- helpers


def sample_poses(T: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Poses T (N, 4, 4) given at samples 0..N-1, at fractional samples ``query`` (M,).

    A smooth interpolant through the samples: a C2 cubic spline of the position
    (``not-a-knot``) and a C2 rotation spline (scipy ``RotationSpline``), so a fast
    reversal (a wipe, a tap) is not cut into straight chords with velocity jumps at every
    video frame, which would read as mm-level tracking error against the robot's smooth
    motion. Queries outside [0, N-1] are clamped to the end poses.
    """
    from scipy.interpolate import CubicSpline
    from scipy.spatial.transform import RotationSpline

    T = np.asarray(T, dtype=float)
    n = T.shape[0]
    x = np.clip(np.asarray(query, dtype=float), 0.0, n - 1)
    out = np.repeat(np.eye(4)[None], x.shape[0], axis=0)
    if n == 1:
        out[:] = T[0]
        return out
    grid = np.arange(n, dtype=float)
    rotations = Rotation.from_matrix(T[:, :3, :3])
    if n >= 4:
        out[:, :3, :3] = RotationSpline(grid, rotations)(x).as_matrix()
        out[:, :3, 3] = CubicSpline(grid, T[:, :3, 3], axis=0)(x)
    else:
        out[:, :3, :3] = Slerp(grid, rotations)(x).as_matrix()
        for i in range(3):
            out[:, i, 3] = np.interp(x, grid, T[:, i, 3])
    # exactly the samples at integer queries (the splines interpolate them to round-off)
    at = np.isclose(x, np.round(x), atol=1e-12)
    out[at] = T[np.round(x[at]).astype(int)]
    return out


def _offset(T_world_tcp: np.ndarray, direction: np.ndarray, distance: float) -> np.ndarray:
    """The TCP pose translated ``distance`` metres along the world unit vector ``direction``."""
    T = np.array(T_world_tcp, dtype=float)
    T[:3, 3] = T[:3, 3] + distance * np.asarray(direction, dtype=float)
    return T


def _line_waypoints(
    panda: RobotModel,
    T_fixed: np.ndarray,
    q_fixed: np.ndarray,
    direction: np.ndarray,
    distance: float,
    n: int,
    settings: PlanSettings,
    what: str,
) -> tuple[np.ndarray, float]:
    """IK along the line from ``T_fixed`` (at ``q_fixed``) ``distance`` m along ``direction``.

    Returns the joint waypoints (n, nj) ordered from the fixed end outwards and the
    largest TCP position error of the waypoints (m). Each IK is seeded by its
    neighbour, so the path stays on one branch; a failure or a jump larger than
    ``max_waypoint_jump_rad`` raises :class:`ApproachInfeasible`.
    """
    data = panda.new_data()
    qs = [np.asarray(q_fixed, dtype=float)]
    worst = 0.0
    for k in range(1, n):
        T_k = _offset(T_fixed, direction, distance * k / (n - 1))
        res = solve_ik(panda, T_k, qs[-1], data=data)
        if not res.success:
            raise ApproachInfeasible(
                f"{what}: no IK solution {distance * k / (n - 1):.3f} m along the line "
                f"(position error {res.position_error_m * 1000:.1f} mm)"
            )
        jump = float(np.max(np.abs(res.q - qs[-1])))
        if jump > settings.max_waypoint_jump_rad:
            raise ApproachInfeasible(
                f"{what}: IK jumps {jump:.2f} rad between line waypoints (branch change)"
            )
        worst = max(worst, res.position_error_m)
        qs.append(res.q)
    return np.stack(qs), worst


@dataclass(frozen=True)
class _Line:
    waypoints: np.ndarray
    ik_error_m: float
    direction: str
    length_m: float
    tried: list[str]


def _find_line(
    panda: RobotModel,
    T_fixed: np.ndarray,
    q_fixed: np.ndarray,
    directions: list[tuple[str, np.ndarray]],
    length: float,
    settings: PlanSettings,
    what: str,
) -> _Line:
    """The first feasible straight TCP line: each direction at each fraction of ``length``.

    ``directions``: (label, world unit vector), in order of preference. Raises
    :class:`ApproachInfeasible` listing every attempt when none is feasible.
    """
    tried: list[str] = []
    n = settings.approach_waypoints
    for label, direction in directions:
        for frac in settings.line_fallback_fractions:
            L = length * frac
            try:
                W, err = _line_waypoints(panda, T_fixed, q_fixed, direction, L, n, settings, what)
            except ApproachInfeasible as exc:
                tried.append(f"{label} {L:.3f} m: {str(exc).split(': ', 1)[-1]}")
                continue
            return _Line(W, err, label, L, tried)
    raise ApproachInfeasible(
        f"{what}: no straight TCP line is reachable (" + "; ".join(tried) + ")"
    )


def _line_segment(
    name: str, W: np.ndarray, distance: float, panda: RobotModel, s: PlanSettings
) -> RestToRest:
    """Rest-to-rest timing of a TCP line, with the TCP speed capped."""
    # minimum-jerk peak TCP speed on a straight line = 1.875 * L / T
    min_T = 1.875 * distance / s.max_tcp_speed_mps
    return rest_to_rest(
        W,
        panda.v_max,
        panda.a_max,
        velocity_scale=s.velocity_scale,
        acceleration_scale=s.acceleration_scale,
        min_duration=min_T,
        name=name,
    )


def _joint_move(name: str, q0: np.ndarray, q1: np.ndarray, panda: RobotModel, s: PlanSettings):
    return rest_to_rest(
        np.stack([q0, q1]),
        panda.v_max,
        panda.a_max,
        velocity_scale=s.velocity_scale,
        acceleration_scale=s.acceleration_scale,
        name=name,
    )


def limit_usage(
    panda: RobotModel, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, *, dt: float | None = None
) -> LimitUsage:
    """Largest fractions of the joint position, velocity and acceleration limits used."""
    mid = 0.5 * (panda.q_lower + panda.q_upper)
    half = 0.5 * (panda.q_upper - panda.q_lower)
    p = np.abs(q - mid) / half
    v = np.abs(qd) / panda.v_max
    a = np.abs(qdd) / panda.a_max
    pj, vj, aj = (int(np.argmax(np.max(x, axis=0))) for x in (p, v, a))
    pm, vm, am = float(p.max()), float(v.max()), float(a.max())
    return LimitUsage(
        position=pm,
        velocity=vm,
        acceleration=am,
        position_joint=pj + 1,
        velocity_joint=vj + 1,
        acceleration_joint=aj + 1,
        within=bool(pm <= 1.0 and vm <= 1.0 + 1e-9 and am <= 1.0 + 1e-9),
        jerk=(
            float(np.max(np.abs(np.diff(qdd, axis=0)) / dt / _jerk_limits(panda)))
            if dt is not None and q.shape[0] > 1
            else 0.0
        ),
    )


def _jerk_limits(robot: RobotModel) -> np.ndarray:
    """(nj,) jerk limits, rad/s^3: the description's, or the Panda's data sheet."""
    return robot.j_max if robot.j_max is not None else JERK_LIMITS


#: Yaw angles about the TCP approach axis tried by the joint-space retreat, rad (the
#: parallel-jaw gripper is open: its orientation about z no longer matters).
RETREAT_YAWS = np.radians([0.0, 30.0, -30.0, 60.0, -60.0, 90.0, -90.0, 120.0, -120.0, 180.0])
#: Tilts of the approach axis tried with each yaw, rad.
RETREAT_TILTS = np.radians([0.0, 15.0, 30.0])


def retreat_clears(tcp: np.ndarray, *, cone_deg: float = 45.0, sag_m: float = 1e-3) -> bool:
    """Whether a sampled TCP path (S, 4, 4) leaves its start upward, inside a cone.

    Every sample is no lower than the previous one (``sag_m`` slack) and within
    ``cone_deg`` of the vertical above the first sample (2 mm slack near the start): the
    gripper withdraws from the released object without sweeping sideways through the
    scene around it. World frame, metres.
    """
    p = tcp[:, :3, 3] - tcp[0, :3, 3]
    rise = p[:, 2]
    side = np.linalg.norm(p[:, :2], axis=1)
    monotone = bool(np.all(np.diff(rise) >= -sag_m))
    cone = bool(np.all(side <= np.tan(np.radians(cone_deg)) * np.maximum(rise, 0.0) + 0.002))
    return monotone and cone


def joint_space_retreat(
    panda: RobotModel, q_release: np.ndarray, distance: float, *, samples: int = 21
) -> tuple[np.ndarray, str]:
    """A joint-space retreat from ``q_release``: (waypoints (2, nj), description).

    Targets: the release TCP pose raised ``distance`` m along world +z, turned about the
    TCP z axis by each of :data:`RETREAT_YAWS` and tilted by :data:`RETREAT_TILTS`; the
    first whose IK succeeds (seeded from ``q_release``) and whose joint-space
    minimum-jerk path :func:`retreat_clears` is used. Raises :class:`RetreatInfeasible`.
    """
    data = panda.new_data()
    q0 = np.asarray(q_release, dtype=float)
    T0 = tcp_pose(panda, q0, data)
    s = np.linspace(0.0, 1.0, samples)
    blend = 10 * s**3 - 15 * s**4 + 6 * s**5  # minimum-jerk profile of a rest-to-rest move
    for tilt in RETREAT_TILTS:
        for yaw in RETREAT_YAWS:
            T = T0.copy()
            T[:3, :3] = (
                T0[:3, :3]
                @ Rotation.from_rotvec([0.0, 0.0, yaw]).as_matrix()
                @ Rotation.from_rotvec([tilt, 0.0, 0.0]).as_matrix()
            )
            T[2, 3] += distance
            res = solve_ik(panda, T, q0, data=data)
            if not res.success:
                continue
            path = q0 + blend[:, None] * (res.q - q0)
            tcp = np.stack([tcp_pose(panda, qq, data) for qq in path])
            if retreat_clears(tcp):
                yaw_d, tilt_d = np.degrees(yaw), np.degrees(tilt)
                what = f"joint_space (yaw {yaw_d:.0f} deg, tilt {tilt_d:.0f} deg)"
                return np.stack([q0, res.q]), what
    if q0.shape[0] < 6:
        found = _least_tilted_retreat(panda, q0, distance, blend)
        if found is not None:
            return found
    raise RetreatInfeasible(
        f"retreat: no joint-space retreat rises {distance:.3f} m inside the clearance cone"
    )


def _least_tilted_retreat(
    robot: RobotModel, q0: np.ndarray, distance: float, blend: np.ndarray
) -> tuple[np.ndarray, str] | None:
    """On an arm with fewer than six joints: the TCP raised ``distance`` m along world +z
    with only its position fixed, the approach axis tilted from the release's as little as
    the arm allows (roll free), if its minimum-jerk joint path :func:`retreat_clears`.

    A 5-joint arm cannot hold a full pose while it rises (the SO-101 releasing the bar at
    7.5 cm has its wrist_flex at its limit: every full-pose target misses by 19-57 deg,
    ``benchmarks/so101_retreat_diag.py``); the open gripper only needs to leave upward.
    """
    from strep.robots.explain import least_tilted_rise

    tilt, q1 = least_tilted_rise(robot, q0, distance)
    if not np.isfinite(tilt):
        return None
    data = robot.new_data()
    path = q0 + blend[:, None] * (q1 - q0)
    if not retreat_clears(np.stack([tcp_pose(robot, q, data) for q in path])):
        return None
    return np.stack([q0, q1]), f"joint_space, position only (approach tilted {tilt:.0f} deg)"


# --------------------------------------------------------------------------- assembly


def assemble_plan(
    panda: RobotModel,
    motion: TaskMotion,
    reference: ObjectReference,
    T_world_obj0: np.ndarray,
    *,
    settings: PlanSettings | None = None,
) -> Plan:
    """The complete plan of the module docstring for one candidate's task motion.

    ``reference`` is the object reference tau-hat^d the knots track (its samples are
    indexed by ``motion.knot_sample_index``); ``T_world_obj0`` (4, 4) the object's
    initial (resting) pose. Raises :class:`ApproachInfeasible` when the approach or
    retreat line cannot be followed.
    """
    s = (settings if settings is not None else PlanSettings()).for_robot(panda)
    dt = 1.0 / s.rate_hz
    q_knots = np.asarray(motion.q, dtype=float)
    q_start = np.asarray(s.q_start, dtype=float) if s.q_start is not None else panda.q_ready.copy()
    data = panda.new_data()
    T_grasp = tcp_pose(panda, q_knots[0], data)
    T_release = tcp_pose(panda, q_knots[-1], data)
    app = _approach_line(panda, T_grasp, q_knots[0], s)
    ret = _retreat_line(panda, T_release, q_knots[-1], s)
    task = retime_knots(
        q_knots,
        motion.knot_time_s,
        panda.v_max,
        panda.a_max,
        velocity_scale=s.velocity_scale,
        acceleration_scale=s.acceleration_scale,
        q_lower=panda.q_lower,
        q_upper=panda.q_upper,
    )
    timed = _timed(_plan_segments(panda, q_knots, q_start, app, ret, task, s), dt)
    sm = _sample_segments(timed, dt, panda.nq, motion, reference)
    tcp = np.stack([tcp_pose(panda, qq, data) for qq in sm.q])
    achieved, obj_ref = _object_poses(sm, tcp, motion, reference, T_world_obj0)
    return Plan(
        t=sm.t,
        q=sm.q,
        qd=sm.qd,
        qdd=sm.qdd,
        gripper=sm.gripper,
        tcp=tcp,
        object_reference=obj_ref,
        object_achieved=achieved,
        phase=sm.phase,
        grasp=T_grasp,
        grasp_index=int(sm.grasp_index),
        release_index=int(sm.release_index),
        rate_hz=float(s.rate_hz),
        events=_events(sm, reference, return_to_start=s.return_to_start),
        segments=_segment_info(timed, sm.t, sm.starts, dt),
        retiming=task.report,
        limits=limit_usage(panda, sm.q, sm.qd, sm.qdd, dt=dt),
        lines=_lines_record(tcp, sm.starts, sm.grasp_index, app, ret, s),
    )


def _approach_line(
    panda: RobotModel, T_grasp: np.ndarray, q_grasp: np.ndarray, s: PlanSettings
) -> _Line:
    """The approach line, its waypoints solved outward from the grasp (grasp first)."""
    return _find_line(
        panda,
        T_grasp,
        q_grasp,
        [("tcp_-z", -T_grasp[:3, 2])],
        s.pregrasp_offset_m,
        s,
        "approach",
    )


def _retreat_line(
    panda: RobotModel, T_release: np.ndarray, q_release: np.ndarray, s: PlanSettings
) -> _Line:
    """The retreat from the release: a straight line along TCP -z (or world +z), else the
    joint-space retreat (:func:`joint_space_retreat`); :class:`RetreatInfeasible` when
    none clears the scene."""
    ret_dirs = [("tcp_-z", -T_release[:3, 2])]
    if s.retreat_fallback_world_up:
        ret_dirs.append(("world_+z", np.array([0.0, 0.0, 1.0])))
    try:
        return _find_line(panda, T_release, q_release, ret_dirs, s.retreat_offset_m, s, "retreat")
    except ApproachInfeasible as exc:
        if not s.retreat_fallback_joint_space:
            raise RetreatInfeasible(str(exc)) from None
        try:
            W, how = joint_space_retreat(panda, q_release, s.retreat_offset_m)
        except RetreatInfeasible as exc2:
            raise RetreatInfeasible(f"{exc}; {exc2}") from None
        return _Line(W, 0.0, how, s.retreat_offset_m, [str(exc).split(": ", 1)[-1]])


def _plan_segments(
    panda: RobotModel,
    q_knots: np.ndarray,
    q_start: np.ndarray,
    app: _Line,
    ret: _Line,
    task: TaskSpline,
    s: PlanSettings,
) -> list[tuple[Segment, int, float]]:
    """The plan's segments in order, each with its phase label and gripper command (m):
    to_pregrasp, approach, close, task, release, retreat and (optionally) to_ready."""
    W_app = app.waypoints[::-1]  # pre-grasp first
    W_ret = ret.waypoints
    q_pre, q_after = W_app[0], W_ret[-1]
    g_open = float(s.gripper_open_m) if s.gripper_open_m is not None else 0.0
    plan_segments: list[tuple[Segment, int, float]] = [  # (segment, phase label, gripper)
        (_joint_move("to_pregrasp", q_start, q_pre, panda, s), PHASE_APPROACH, g_open),
        (
            _line_segment("approach", W_app, app.length_m, panda, s),
            PHASE_APPROACH,
            g_open,
        ),
        (Hold("close", q_knots[0], s.close_dwell_s), PHASE_APPROACH, s.grasp_command_m),
        (task, 0, s.grasp_command_m),
        (Hold("release", q_knots[-1], s.release_dwell_s), PHASE_RELEASE, g_open),
        (
            _line_segment("retreat", W_ret, ret.length_m, panda, s),
            PHASE_RELEASE,
            g_open,
        ),
    ]
    if s.return_to_start:
        plan_segments.append(
            (_joint_move("to_ready", q_after, q_start, panda, s), PHASE_RELEASE, g_open)
        )
    return plan_segments


def _timed(
    plan_segments: list[tuple[Segment, int, float]], dt: float
) -> list[tuple[Segment, int, float, int]]:
    """Each segment with its duration rounded up to whole control periods (only ever
    slows a motion down), and its number of control periods."""
    timed: list[tuple[Segment, int, float, int]] = []
    for seg, label, grip in plan_segments:
        d = round_up(seg.duration, dt)
        seg_r = seg if np.isclose(d, seg.duration, atol=1e-12) else seg.stretched(d)
        timed.append((seg_r, label, grip, round(d / dt)))
    return timed


@dataclass(frozen=True)
class _Samples:
    """The timed segments sampled every ``dt`` s (M samples): ``t`` (M,) s, ``q``, ``qd``,
    ``qdd`` (M, nj), ``gripper`` (M,) m, ``phase`` (M,) labels, ``ref_sample`` (M,) the
    fractional reference sample during the task motion (NaN elsewhere), ``starts`` each
    segment's first sample (and ``end``)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    gripper: np.ndarray
    phase: np.ndarray
    ref_sample: np.ndarray
    starts: dict[str, int]

    @property
    def grasp_index(self) -> int:
        return self.starts["close"]

    @property
    def release_index(self) -> int:
        return self.starts["release"]


def _sample_segments(
    timed: list[tuple[Segment, int, float, int]],
    dt: float,
    nq: int,
    motion: TaskMotion,
    reference: ObjectReference,
) -> _Samples:
    """Every segment evaluated at its control samples, back to back; during the task
    motion the phase label is the skill phase of the reference sample being tracked."""
    M = sum(n for *_, n in timed) + 1
    t = np.arange(M) * dt
    q = np.zeros((M, nq))
    qd = np.zeros((M, nq))
    qdd = np.zeros((M, nq))
    gripper = np.zeros(M)
    phase = np.zeros(M, dtype=np.int64)
    ref_sample = np.full(M, np.nan)  # fractional reference sample during the task motion
    starts: dict[str, int] = {}
    start = 0
    for k, (seg, label, grip, n) in enumerate(timed):
        last = k == len(timed) - 1
        sel = np.arange(start, start + n + (1 if last else 0))
        starts[seg.name] = start
        if sel.size:
            local = (sel - start) * dt
            qs, vs, as_ = seg.evaluate(local)
            q[sel], qd[sel], qdd[sel] = qs, vs, as_
            gripper[sel] = grip
            phase[sel] = label
            if isinstance(seg, TaskSpline):
                demo_abs = seg.demo_time(local) + float(motion.knot_time_s[0])
                sf = np.interp(demo_abs, motion.knot_time_s, motion.knot_sample_index)
                ref_sample[sel] = sf
                ph = reference.phase[np.clip(np.floor(sf + 1e-9).astype(int), 0, None)]
                phase[sel] = ph
        start += n
    starts["end"] = M - 1
    return _Samples(t, q, qd, qdd, gripper, phase, ref_sample, starts)


def _object_poses(
    sm: _Samples,
    tcp: np.ndarray,
    motion: TaskMotion,
    reference: ObjectReference,
    T_world_obj0: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """(achieved, reference) object poses (M, 4, 4), world frame: the resting pose until
    the grasp; while grasped FK composed with ``T_tcp_obj`` / the reference on the plan
    clock; from the release on the pose at release / the final reference pose."""
    M = sm.t.shape[0]
    idx = np.arange(M)
    grasp_index, release_index = sm.grasp_index, sm.release_index
    T_obj0 = np.asarray(T_world_obj0, dtype=float)
    attached = (idx >= grasp_index) & (idx < release_index)
    achieved = np.repeat(T_obj0[None], M, axis=0)
    achieved[attached] = tcp[attached] @ motion.T_tcp_obj
    achieved[idx >= release_index] = tcp[release_index] @ motion.T_tcp_obj
    obj_ref = np.repeat(T_obj0[None], M, axis=0)
    in_task = np.isfinite(sm.ref_sample)
    if np.any(in_task):
        obj_ref[in_task] = sample_poses(reference.T_world_obj, sm.ref_sample[in_task])
    last_ref = sample_poses(reference.T_world_obj, np.array([motion.knot_sample_index[-1]]))[0]
    obj_ref[idx >= release_index] = last_ref
    return achieved, obj_ref


def _events(sm: _Samples, reference: ObjectReference, *, return_to_start: bool) -> list[Event]:
    """The plan's named instants (SPEC section 7), sorted by sample: start, pre-grasp,
    grasp, task start, the first sample of each skill phase, release, retreat, end."""
    t, starts = sm.t, sm.starts
    M = t.shape[0]
    events = [
        Event("start", 0.0, 0),
        Event("pregrasp_reached", float(t[starts["approach"]]), starts["approach"]),
        Event("grasp", float(t[sm.grasp_index]), sm.grasp_index),
        Event("task_start", float(t[starts["task"]]), starts["task"]),
    ]
    task_sel = np.flatnonzero(np.isfinite(sm.ref_sample))
    for k, spec in enumerate(reference.phases):
        hit = task_sel[sm.phase[task_sel] == k]
        if hit.size:
            events.append(Event(f"phase:{spec.name}", float(t[hit[0]]), int(hit[0])))
    events += [
        Event("release", float(t[sm.release_index]), sm.release_index),
        Event("retreat_start", float(t[starts["retreat"]]), starts["retreat"]),
    ]
    if return_to_start:
        events.append(Event("retreat_end", float(t[starts["to_ready"]]), starts["to_ready"]))
    events.append(Event("end", float(t[-1]), M - 1))
    events.sort(key=lambda e: (e.index, e.time_s))
    return events


def _segment_info(
    timed: list[tuple[Segment, int, float, int]],
    t: np.ndarray,
    starts: dict[str, int],
    dt: float,
) -> list[dict[str, object]]:
    """plan.json's ``segments``: name, start (s), duration (s), samples and phase label."""
    return [
        {
            "name": seg.name,
            "start_s": round(float(t[starts[seg.name]]), 9),
            "duration_s": round(n * dt, 9),
            "samples": n,
            "phase": label if not isinstance(seg, TaskSpline) else "skill",
        }
        for seg, label, _, n in timed
    ]


def _lines_record(
    tcp: np.ndarray,
    starts: dict[str, int],
    grasp_index: int,
    app: _Line,
    ret: _Line,
    s: PlanSettings,
) -> dict[str, dict[str, Any]]:
    """``Plan.lines``: how straight the sampled approach and retreat are, and which line
    (direction, fallbacks, the attempts out of reach) each used."""
    M = tcp.shape[0]
    lines = {
        "approach": _line_report(tcp[starts["approach"] : grasp_index + 1], s.pregrasp_offset_m),
        "retreat": _line_report(
            tcp[starts["retreat"] : starts.get("to_ready", M - 1) + 1], s.retreat_offset_m
        ),
    }
    for key, line in (("approach", app), ("retreat", ret)):
        lines[key].update(
            waypoint_ik_error_m=line.ik_error_m,
            direction=line.direction,
            fallback=bool(line.tried),
            not_reachable=line.tried,
        )
    return lines


def _line_report(tcp: np.ndarray, length: float) -> dict[str, Any]:
    """How straight a sampled TCP line is: the largest distance from the chord (m)."""
    p = tcp[:, :3, 3]
    a, b = p[0], p[-1]
    d = b - a
    L = float(np.linalg.norm(d))
    if L < 1e-12:
        dev = float(np.max(np.linalg.norm(p - a, axis=1)))
    else:
        u = d / L
        rel = p - a
        dev = float(np.max(np.linalg.norm(rel - np.outer(rel @ u, u), axis=1)))
    return {"length_m": L, "nominal_length_m": float(length), "max_deviation_m": dev}
