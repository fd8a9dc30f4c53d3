"""Time parameterisation of joint motions within the Panda's limits (plan stage).

Three kinds of motion make up a plan (``strep.plan.assemble``), each a
:class:`Segment` that can be evaluated exactly (position, velocity, acceleration) at
any time in ``[0, duration]``:

* :func:`retime_knots` — the task motion. The optimizer's joint knots ``q`` (T, 7)
  come with the *demonstrated* knot times of the source video. A C2 cubic spline with
  zero end velocity (``bc_type="clamped"``) interpolates them. Where the spline's
  velocity or acceleration exceeds the (scaled) limits on a knot interval, that
  interval alone is stretched by its violation ratio ``r = max(|v|/v_max,
  sqrt(|a|/a_max))`` (velocity scales as 1/s and acceleration as 1/s^2 under a time
  stretch s), and the spline is refitted; intervals within the limits keep their
  demonstrated durations. Because a cubic spline couples neighbouring intervals, this
  is iterated a bounded number of times; if it has not converged, one *uniform*
  stretch by the remaining ratio finishes the job. The uniform step is exact: a clamped
  spline with zero end velocities, re-timed uniformly by s, is the same path with
  velocity / s and acceleration / s^2, so the result is within the limits by
  construction (the peaks are computed exactly from the spline's coefficients, not
  sampled). A C2 spline can overshoot between knots; where that would cross a joint
  position limit (knots at a limit), the shape-preserving C1 cubic Hermite with PCHIP
  slopes and zero end slopes is used instead (same procedure, same exact peaks).
* :func:`rest_to_rest` — the approach, retreat and transfer moves. A joint path
  ``q(s)``, s in [0, 1] (a line in joint space, or a cubic spline through IK
  waypoints of a Cartesian line), is timed with the minimum-jerk profile
  ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` (zero velocity and acceleration at both
  ends; peak ds/dt = 1.875 / T, peak |d2s/dt2| = 5.7735 / T^2). The shortest duration
  T meeting the bound ``|q'| ds/dt <= v_max`` and ``|q''| (ds/dt)^2 + |q'| |d2s/dt2| <=
  a_max`` (and an optional Cartesian speed cap) is taken, then checked on a dense grid
  and lengthened if needed — time-optimal up to the profile shape.
* :class:`Hold` — a dwell at one configuration (gripper closing, opening).

Units: seconds, radians, rad/s, rad/s^2. Durations are rounded *up* to whole control
periods by the caller (:meth:`Segment.stretched`), which only slows a motion down.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicHermiteSpline, CubicSpline, PchipInterpolator, PPoly

#: Interpolants of the task motion: C2 clamped cubic spline, or (when the spline would
#: overshoot a joint position limit between knots) a C1 shape-preserving cubic Hermite
#: (PCHIP slopes, zero end slopes), which never leaves the range of neighbouring knots.
TASK_INTERPOLANTS = ("cubic_spline", "pchip")


def interpolate_knots(t: np.ndarray, q: np.ndarray, kind: str) -> PPoly:
    """Piecewise cubic through knots (t, q) with zero velocity at both ends."""
    if kind == "cubic_spline":
        return CubicSpline(t, q, bc_type="clamped", axis=0)
    slopes = PchipInterpolator(t, q, axis=0).derivative()(t)
    slopes[0] = 0.0
    slopes[-1] = 0.0
    return CubicHermiteSpline(t, q, slopes, axis=0)


#: Peak of ds/dtau and |d2s/dtau2| of the minimum-jerk profile on tau in [0, 1].
MINJERK_PEAK_VEL = 1.875
MINJERK_PEAK_ACC = 10.0 / np.sqrt(3.0)


def minjerk(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s, ds/dtau, d2s/dtau2 of the minimum-jerk profile at tau in [0, 1]."""
    t = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    s = t**3 * (10.0 - 15.0 * t + 6.0 * t**2)
    ds = 30.0 * t**2 * (1.0 - t) ** 2
    dds = 60.0 * t * (1.0 - t) * (1.0 - 2.0 * t)
    return s, ds, dds


class Segment:
    """A joint motion over ``[0, duration]`` seconds that can be evaluated exactly."""

    name: str
    duration: float

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, dq/dt, d2q/dt2, each (M, 7), at local times t (M,) in [0, duration]."""
        raise NotImplementedError

    def stretched(self, duration: float) -> Segment:
        """The same path re-timed uniformly to a duration >= the current one."""
        raise NotImplementedError

    @property
    def q_start(self) -> np.ndarray:
        return self.evaluate(np.array([0.0]))[0][0]

    @property
    def q_end(self) -> np.ndarray:
        return self.evaluate(np.array([self.duration]))[0][0]


@dataclass(frozen=True)
class Hold(Segment):
    """Stand still at ``q`` (7,) for ``duration`` seconds."""

    name: str
    q: np.ndarray
    duration: float

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        m = np.asarray(t).shape[0]
        zeros = np.zeros((m, self.q.shape[0]))
        return np.repeat(self.q[None], m, axis=0), zeros, zeros.copy()

    def stretched(self, duration: float) -> Hold:
        return Hold(self.name, self.q, float(duration))


@dataclass(frozen=True)
class RestToRest(Segment):
    """q(s(t / duration)) with s the minimum-jerk profile and q(s) a path on s in [0, 1]."""

    name: str
    path: PPoly
    duration: float
    waypoints: np.ndarray = field(repr=False)

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        T = self.duration
        if T <= 0.0:
            m = np.asarray(t).shape[0]
            q0 = self.waypoints[0]
            z = np.zeros((m, q0.shape[0]))
            return np.repeat(q0[None], m, axis=0), z, z.copy()
        s, ds, dds = minjerk(np.asarray(t, dtype=float) / T)
        q = self.path(s)
        dq_ds = self.path(s, 1)
        d2q_ds2 = self.path(s, 2)
        sd = ds / T
        sdd = dds / T**2
        return q, dq_ds * sd[:, None], d2q_ds2 * (sd**2)[:, None] + dq_ds * sdd[:, None]

    def stretched(self, duration: float) -> RestToRest:
        return RestToRest(self.name, self.path, float(duration), self.waypoints)


@dataclass(frozen=True)
class TaskSpline(Segment):
    """The task motion: a clamped cubic spline through the knots at re-timed times.

    ``knot_times`` (T,) plan-local times of the knots (0 first); ``demo_times`` (T,)
    the demonstrated times of the same knots (0 first). Between knots, plan time maps
    to demonstrated time linearly (:meth:`demo_time`), which is how the object
    reference and the phase labels are carried onto the plan clock.
    """

    name: str
    spline: PPoly
    knot_times: np.ndarray
    demo_times: np.ndarray
    report: RetimingReport
    kind: str = "cubic_spline"

    @property
    def duration(self) -> float:  # type: ignore[override]
        return float(self.knot_times[-1])

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        tt = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        return self.spline(tt), self.spline(tt, 1), self.spline(tt, 2)

    def demo_time(self, t: np.ndarray) -> np.ndarray:
        """Demonstrated (source video) time of plan-local time t.

        A monotone C1 interpolation (PCHIP) of the knots' (plan time, demonstrated time):
        the rate of progress through the demonstration changes smoothly across knots, as
        the joint spline's velocity does (a piecewise-linear map would jump in rate where
        a slowed interval meets a kept one).
        """
        tt = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        return np.asarray(PchipInterpolator(self.knot_times, self.demo_times)(tt))

    def stretched(self, duration: float) -> TaskSpline:
        s = float(duration) / self.duration
        knots = self.knot_times * s
        spline = interpolate_knots(knots, self.spline(self.knot_times), self.kind)
        return TaskSpline(self.name, spline, knots, self.demo_times, self.report, self.kind)


@dataclass(frozen=True)
class RetimingReport:
    """How the demonstrated timing of the task motion was changed.

    ``interval_scale`` (T-1,): plan duration / demonstrated duration of each knot
    interval (1 = demonstrated timing kept); ``iterations`` of local stretching;
    ``uniform_scale`` the final uniform stretch (1 when local stretching sufficed);
    ``demonstrated_duration_s`` and ``duration_s`` before and after.
    """

    interval_scale: np.ndarray
    iterations: int
    uniform_scale: float
    demonstrated_duration_s: float
    duration_s: float
    interpolant: str = "cubic_spline"

    def as_dict(self) -> dict[str, object]:
        return {
            "method": "local interval stretching, then uniform",
            "interpolant": self.interpolant,
            "demonstrated_duration_s": self.demonstrated_duration_s,
            "duration_s": self.duration_s,
            "local_iterations": self.iterations,
            "uniform_scale": self.uniform_scale,
            "intervals_kept": int(np.sum(np.isclose(self.interval_scale, 1.0))),
            "intervals_slowed": int(np.sum(~np.isclose(self.interval_scale, 1.0))),
            "max_interval_scale": float(np.max(self.interval_scale, initial=1.0)),
        }


# --------------------------------------------------------------------------- exact peaks


@dataclass(frozen=True)
class SplinePeaks:
    """Exact per-interval extremes of a cubic spline (each (n_intervals, n_joints))."""

    q_min: np.ndarray
    q_max: np.ndarray
    v_abs: np.ndarray
    a_abs: np.ndarray


def spline_peaks(spline: PPoly) -> SplinePeaks:
    """Exact extremes of position, |velocity|, |acceleration| on every interval.

    For any piecewise cubic (``CubicSpline``, ``CubicHermiteSpline``: a ``PPoly`` of order 4).

    On an interval of length h with local time x, q = c0 x^3 + c1 x^2 + c2 x + c3, so
    v = 3 c0 x^2 + 2 c1 x + c2 (extreme at x = 0, h or x* = -c1 / (3 c0)) and
    a = 6 c0 x + 2 c1 (extreme at x = 0 or h); position extremes lie at the ends or at
    the real roots of v inside the interval.
    """
    c = np.asarray(spline.c)  # (4, n, J)
    h = np.diff(spline.x)[:, None] * np.ones(c.shape[2])[None, :]
    c0, c1, c2, c3 = c[0], c[1], c[2], c[3]

    def q_at(x: np.ndarray) -> np.ndarray:
        return ((c0 * x + c1) * x + c2) * x + c3

    def v_at(x: np.ndarray) -> np.ndarray:
        return (3.0 * c0 * x + 2.0 * c1) * x + c2

    a_abs = np.maximum(np.abs(2.0 * c1), np.abs(6.0 * c0 * h + 2.0 * c1))
    v_abs = np.maximum(np.abs(c2), np.abs(v_at(h)))
    with np.errstate(divide="ignore", invalid="ignore"):
        x_star = np.where(np.abs(c0) > 1e-15, -c1 / (3.0 * c0), -1.0)
    inside = (x_star > 0.0) & (x_star < h)
    v_abs = np.where(inside, np.maximum(v_abs, np.abs(v_at(np.where(inside, x_star, 0.0)))), v_abs)

    q_lo = np.minimum(c3, q_at(h))
    q_hi = np.maximum(c3, q_at(h))
    A, B, C = 3.0 * c0, 2.0 * c1, c2
    disc = B * B - 4.0 * A * C
    for sign in (-1.0, 1.0):
        with np.errstate(divide="ignore", invalid="ignore"):
            root_quad = (-B + sign * np.sqrt(np.maximum(disc, 0.0))) / (2.0 * A)
            root_lin = -C / B
        root = np.where(np.abs(A) > 1e-15, root_quad, np.where(np.abs(B) > 1e-15, root_lin, -1.0))
        ok = (disc >= 0.0) & (root > 0.0) & (root < h)
        val = q_at(np.where(ok, root, 0.0))
        q_lo = np.where(ok, np.minimum(q_lo, val), q_lo)
        q_hi = np.where(ok, np.maximum(q_hi, val), q_hi)
    return SplinePeaks(q_min=q_lo, q_max=q_hi, v_abs=v_abs, a_abs=a_abs)


def _interval_ratio(peaks: SplinePeaks, v_lim: np.ndarray, a_lim: np.ndarray) -> np.ndarray:
    """r_i = max_j max(|v|/v_lim, sqrt(|a|/a_lim)): the time stretch interval i needs."""
    return np.max(np.maximum(peaks.v_abs / v_lim, np.sqrt(peaks.a_abs / a_lim)), axis=1)


# --------------------------------------------------------------------------- task motion


def retime_knots(
    q_knots: np.ndarray,
    demo_times: np.ndarray,
    v_max: np.ndarray,
    a_max: np.ndarray,
    *,
    velocity_scale: float = 1.0,
    acceleration_scale: float = 1.0,
    q_lower: np.ndarray | None = None,
    q_upper: np.ndarray | None = None,
    max_local_iterations: int = 30,
    name: str = "task",
) -> TaskSpline:
    """Time the task motion through ``q_knots`` (T, 7), keeping ``demo_times`` (T,) where
    the limits allow (module docstring). Limits used: ``velocity_scale * v_max`` rad/s,
    ``acceleration_scale * a_max`` rad/s^2. Returns a :class:`TaskSpline` whose exact
    velocity and acceleration peaks are within those limits. With ``q_lower`` /
    ``q_upper`` given, a C2 spline that would leave the position limits between knots is
    replaced by the shape-preserving C1 interpolant (``TASK_INTERPOLANTS``).
    """
    q = np.asarray(q_knots, dtype=float)
    t_demo = np.asarray(demo_times, dtype=float)
    if q.ndim != 2 or q.shape[0] < 2 or t_demo.shape != (q.shape[0],):
        raise ValueError("retime_knots: need q_knots (T>=2, J) and demo_times (T,)")
    t_demo = t_demo - t_demo[0]
    h_demo = np.diff(t_demo)
    if np.any(h_demo <= 0.0) or not np.all(np.isfinite(h_demo)):
        raise ValueError("retime_knots: knot times must be strictly increasing")
    v_lim = velocity_scale * np.asarray(v_max, dtype=float)
    a_lim = acceleration_scale * np.asarray(a_max, dtype=float)
    seg = _retime(q, t_demo, h_demo, v_lim, a_lim, "cubic_spline", max_local_iterations, name)
    if q_lower is not None and q_upper is not None:
        peaks = spline_peaks(seg.spline)
        lo = np.minimum(np.asarray(q_lower, dtype=float), q.min(axis=0))
        hi = np.maximum(np.asarray(q_upper, dtype=float), q.max(axis=0))
        if np.any(peaks.q_min < lo - 1e-12) or np.any(peaks.q_max > hi + 1e-12):
            seg = _retime(q, t_demo, h_demo, v_lim, a_lim, "pchip", max_local_iterations, name)
    return seg


def _retime(
    q: np.ndarray,
    t_demo: np.ndarray,
    h_demo: np.ndarray,
    v_lim: np.ndarray,
    a_lim: np.ndarray,
    kind: str,
    max_local_iterations: int,
    name: str,
) -> TaskSpline:
    def fit(h: np.ndarray) -> PPoly:
        return interpolate_knots(np.concatenate([[0.0], np.cumsum(h)]), q, kind)

    h = h_demo.copy()
    iterations = 0
    spline = fit(h)
    for iterations in range(max_local_iterations + 1):
        r = _interval_ratio(spline_peaks(spline), v_lim, a_lim)
        if float(r.max()) <= 1.0:
            break
        if iterations == max_local_iterations:
            break
        # Stretch only the violating intervals, a little beyond their ratio so the
        # coupling of the spline does not need many rounds to settle.
        h = np.where(r > 1.0, h * r * 1.02, h)
        spline = fit(h)
    r_max = float(_interval_ratio(spline_peaks(spline), v_lim, a_lim).max())
    uniform = 1.0
    if r_max > 1.0:
        # Exact: zero end velocity -> a uniform stretch s scales v by 1/s and a by 1/s^2
        # (both interpolants are covariant under a uniform time scaling).
        uniform = r_max * (1.0 + 1e-9)
        h = h * uniform
        spline = fit(h)
    knots = np.concatenate([[0.0], np.cumsum(h)])
    report = RetimingReport(
        interval_scale=h / h_demo,
        iterations=int(iterations),
        uniform_scale=float(uniform),
        demonstrated_duration_s=float(t_demo[-1]),
        duration_s=float(knots[-1]),
        interpolant=kind,
    )
    return TaskSpline(name, spline, knots, t_demo, report, kind)


# --------------------------------------------------------------------------- rest to rest


LIMIT_RATIO_RTOL = 1e-9
"""Relative excess over a limit that :func:`rest_to_rest` reads as rounding noise."""


def rest_to_rest(
    waypoints: np.ndarray,
    v_max: np.ndarray,
    a_max: np.ndarray,
    *,
    velocity_scale: float = 1.0,
    acceleration_scale: float = 1.0,
    min_duration: float = 0.0,
    name: str = "move",
) -> RestToRest:
    """Shortest minimum-jerk timing of the joint path through ``waypoints`` (W>=2, J).

    The path q(s) is linear for two waypoints, otherwise the shape-preserving PCHIP
    interpolant over uniformly spaced s in [0, 1] (it never leaves the range of
    neighbouring waypoints, so waypoints within the joint limits give a path within them).
    The duration is the smallest T satisfying the bound of the module docstring, then
    lengthened by 2 % steps until a dense check (400 samples) of the exact derivatives is
    within the limits.
    """
    W = np.asarray(waypoints, dtype=float)
    if W.ndim != 2 or W.shape[0] < 2:
        raise ValueError("rest_to_rest: need waypoints (W>=2, J)")
    s_knots = np.linspace(0.0, 1.0, W.shape[0])
    path: PPoly = (
        PchipInterpolator(s_knots, W, axis=0)
        if W.shape[0] >= 3
        else CubicSpline(s_knots, W, bc_type="natural", axis=0)
    )
    v_lim = velocity_scale * np.asarray(v_max, dtype=float)
    a_lim = acceleration_scale * np.asarray(a_max, dtype=float)
    s = np.linspace(0.0, 1.0, 401)
    d1 = np.max(np.abs(path(s, 1)), axis=0)
    d2 = np.max(np.abs(path(s, 2)), axis=0)
    T_vel = MINJERK_PEAK_VEL * d1 / v_lim
    T_acc = np.sqrt((MINJERK_PEAK_VEL**2 * d2 + MINJERK_PEAK_ACC * d1) / a_lim)
    T = float(max(np.max(T_vel), np.max(T_acc), min_duration))
    seg = RestToRest(name, path, T, W)
    if T <= 0.0:
        return seg
    for _ in range(50):
        _, v, a = seg.evaluate(np.linspace(0.0, seg.duration, 401))
        ratio = max(float(np.max(np.abs(v) / v_lim)), float(np.sqrt(np.max(np.abs(a) / a_lim))))
        # The analytic T puts a peak exactly at its limit; evaluated, that peak is
        # 1 +- a few ulp. Rounding noise must not buy a 2 % stretch.
        if ratio <= 1.0 + LIMIT_RATIO_RTOL:
            break
        seg = seg.stretched(seg.duration * max(ratio, 1.02))
    return seg


def round_up(duration: float, dt: float) -> float:
    """``duration`` rounded up to a whole number of control periods ``dt`` (>= 0)."""
    n = int(np.ceil(duration / dt - 1e-9))
    return max(n, 0) * dt
