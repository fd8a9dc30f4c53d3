"""Time parameterisation: exact peaks, limits respected, demonstrated timing kept."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from strep.optimize.robot import load_panda
from strep.plan.timing import (
    MINJERK_PEAK_VEL,
    minjerk,
    rest_to_rest,
    retime_knots,
    round_up,
    spline_peaks,
)

PANDA = load_panda()


def _dense_ratios(seg, n: int = 20001) -> tuple[float, float]:
    t = np.linspace(0.0, seg.duration, n)
    knots = getattr(seg, "knot_times", None)
    if knots is not None:  # a cubic spline's acceleration peaks sit on its knots
        t = np.sort(np.concatenate([t, knots]))
    _, v, a = seg.evaluate(t)
    return float(np.max(np.abs(v) / PANDA.v_max)), float(np.max(np.abs(a) / PANDA.a_max))


def test_minjerk_profile_ends_at_rest_and_peaks_as_documented() -> None:
    tau = np.linspace(0.0, 1.0, 100001)
    s, ds, dds = minjerk(tau)
    assert s[0] == 0.0 and np.isclose(s[-1], 1.0)
    assert ds[0] == 0.0 and ds[-1] == 0.0 and dds[0] == 0.0 and abs(dds[-1]) < 1e-12
    assert np.isclose(ds.max(), 1.875, atol=1e-6)
    assert np.isclose(np.abs(dds).max(), 10.0 / np.sqrt(3.0), atol=1e-4)
    # the derivatives are the derivatives
    assert np.allclose(np.gradient(s, tau)[1:-1], ds[1:-1], atol=1e-4)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), step=st.floats(0.005, 0.2), fps=st.floats(10.0, 60.0))
def test_retimed_spline_is_within_limits_and_peaks_are_exact(
    seed: int, step: float, fps: float
) -> None:
    rng = np.random.default_rng(seed)
    q = np.cumsum(rng.normal(0.0, step, (25, 7)), axis=0)
    seg = retime_knots(q, np.arange(25) / fps, PANDA.v_max, PANDA.a_max, velocity_scale=0.9)
    peaks = spline_peaks(seg.spline)
    v_dense, a_dense = _dense_ratios(seg)
    v_exact = float(np.max(peaks.v_abs / PANDA.v_max))
    a_exact = float(np.max(peaks.a_abs / PANDA.a_max))
    assert v_dense <= v_exact + 1e-9 and a_dense <= a_exact + 1e-9
    assert v_exact - v_dense < 1e-3 and a_exact - a_dense < 1e-3
    assert v_exact <= 0.9 + 1e-9 and a_exact <= 1.0 + 1e-9
    # passes through every knot, starts and ends at rest
    assert np.allclose(seg.spline(seg.knot_times), q)
    _, v, _ = seg.evaluate(np.array([0.0, seg.duration]))
    assert np.allclose(v, 0.0)
    assert np.all(seg.report.interval_scale >= 1.0 - 1e-12)


def test_slow_demonstration_keeps_its_timing() -> None:
    t = np.linspace(0.0, 3.0, 31)
    q = 0.2 * np.sin(np.pi * t / 3.0)[:, None] * np.ones(7)
    seg = retime_knots(q, t, PANDA.v_max, PANDA.a_max)
    assert np.allclose(seg.knot_times, t)
    assert seg.report.uniform_scale == 1.0 and seg.report.iterations == 0


def test_a_fast_burst_is_slowed_locally_and_the_rest_keeps_its_timing() -> None:
    t = np.arange(61) / 30.0
    q = np.zeros((61, 7))
    q[:, 0] = 0.05 * t  # slow creep
    q[30:, 0] += 0.6  # a 0.6 rad jump in one frame (18 rad/s)
    seg = retime_knots(q, t, PANDA.v_max, PANDA.a_max)
    scale = seg.report.interval_scale
    assert scale[29] > 5.0  # the jump was slowed down a lot
    assert np.allclose(scale[:20], 1.0) and np.allclose(scale[40:], 1.0)
    v, a = _dense_ratios(seg)
    assert v <= 1.0 + 1e-9 and a <= 1.0 + 1e-9
    # demo_time maps plan knots back onto the demonstrated clock
    assert np.allclose(seg.demo_time(seg.knot_times), t)


def test_stretched_task_spline_is_the_same_path_slower() -> None:
    rng = np.random.default_rng(1)
    q = np.cumsum(rng.normal(0.0, 0.02, (12, 7)), axis=0)
    seg = retime_knots(q, np.arange(12) / 10.0, PANDA.v_max, PANDA.a_max)
    slow = seg.stretched(seg.duration * 2.0)
    tt = np.linspace(0.0, seg.duration, 50)
    q1, v1, a1 = seg.evaluate(tt)
    q2, v2, a2 = slow.evaluate(2.0 * tt)
    assert np.allclose(q1, q2) and np.allclose(v1, 2.0 * v2) and np.allclose(a1, 4.0 * a2)


def test_rest_to_rest_is_within_limits_and_at_rest_at_both_ends() -> None:
    q0 = np.zeros(7)
    q1 = np.array([1.0, -0.5, 0.3, -1.0, 0.2, 1.5, -2.0])
    seg = rest_to_rest(np.stack([q0, q1]), PANDA.v_max, PANDA.a_max)
    q, v, a = seg.evaluate(np.array([0.0, seg.duration]))
    assert np.allclose(q[0], q0) and np.allclose(q[1], q1)
    assert np.allclose(v, 0.0) and np.allclose(a, 0.0)
    vr, ar = _dense_ratios(seg)
    assert vr <= 1.0 and ar <= 1.0
    assert max(vr, ar) > 0.9  # and not needlessly slow: one limit is nearly reached
    # a curved waypoint path with a duration floor
    W = np.stack([q0, 0.5 * q1 + 0.1, q1])
    seg2 = rest_to_rest(W, PANDA.v_max, PANDA.a_max, min_duration=5.0)
    assert seg2.duration >= 5.0
    assert np.allclose(seg2.evaluate(np.array([seg2.duration / 2]))[0][0], W[1])


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(0.01, 2.5), min_size=7, max_size=7),
    st.floats(0.5, 2.5),
)
def test_straight_move_takes_exactly_the_analytic_time(distances: list[float], v: float) -> None:
    """A straight two-waypoint move peaks exactly at its velocity limit at the analytic T;
    its evaluated peak, 1 +- a few ulp of the limit, must not lengthen it by a 2 % step
    (before the fix 11 of 300 random moves were stretched on rounding noise)."""
    d = np.asarray(distances)
    W = np.stack([np.zeros(7), d])
    seg = rest_to_rest(W, np.full(7, v), np.full(7, 1.0e3))
    T = MINJERK_PEAK_VEL * float(d.max()) / v
    assert abs(seg.duration / T - 1.0) < 1e-6


def test_round_up_only_lengthens() -> None:
    assert round_up(0.0, 0.01) == 0.0
    assert np.isclose(round_up(0.123, 0.01), 0.13)
    assert np.isclose(round_up(0.12, 0.01), 0.12)


def test_knots_at_a_position_limit_never_overshoot_it() -> None:
    # a joint that rises to its upper limit, dwells there and comes back: a C2 spline
    # overshoots the plateau, the shape-preserving fallback does not
    t = np.arange(40) / 30.0
    q = np.zeros((40, 7))
    up = PANDA.q_upper[6]
    q[:, 6] = np.clip(up - 0.5 + 0.08 * np.arange(40) - 0.004 * np.arange(40) ** 2 + 0.3, None, up)
    q[10:20, 6] = up
    free = retime_knots(q, t, PANDA.v_max, PANDA.a_max)
    assert spline_peaks(free.spline).q_max[:, 6].max() > up  # the C2 spline overshoots
    seg = retime_knots(q, t, PANDA.v_max, PANDA.a_max, q_lower=PANDA.q_lower, q_upper=PANDA.q_upper)
    assert seg.kind == "pchip" and seg.report.interpolant == "pchip"
    peaks = spline_peaks(seg.spline)
    assert peaks.q_max[:, 6].max() <= up + 1e-12
    qq, v, _ = seg.evaluate(np.linspace(0.0, seg.duration, 5001))
    assert qq[:, 6].max() <= up + 1e-12
    assert np.max(np.abs(v) / PANDA.v_max) <= 1.0 + 1e-9
    assert np.allclose(seg.spline(seg.knot_times), q) and np.allclose(v[[0, -1]], 0.0)
    slow = seg.stretched(seg.duration * 1.5)
    assert slow.kind == "pchip" and np.allclose(slow.evaluate(np.array([0.0]))[0], q[0])
