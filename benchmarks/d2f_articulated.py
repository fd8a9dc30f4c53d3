"""Why the Dream2Flow-style baseline fails the drawer and the door: input or planner.

One protocol I case (the source configuration, ``--demo D``) of ``drawer_matching`` or
``microwave_opening``, the shared grasp of protocol I. The task check's metrics (the
drawer: extension, lateral deviation from the slide axis, handle rotation; the door:
opening at release, deviation from the hinge circle) for:

- the source demonstration itself (the truth; must pass);
- the rigid motion of the baseline's own input particles (Kabsch from frame 0, applied to
  the object's frame-0 pose): what a planner that tracked its input exactly would do;
- the Dream2Flow-style planner as the baseline, each bench variant
  (:data:`strep.bench.baselines.dream2flow.VARIANTS`), and probes that are not bench
  variants: 1000 LM iterations, the smoothness and rate variants together, and those
  two with the orientation term.

With the mean particle error each planner leaves and its CPU seconds, so a failure can be
told apart as the input's (the rigid fit fails too) or the planner's (the fit passes).

    .venv/bin/python benchmarks/d2f_articulated.py -t drawer_matching [--demo 0]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

KEYS = {
    "drawer_matching": ("extension_m", "max_lateral_m", "max_handle_rotation_deg"),
    "microwave_opening": ("opening_deg", "required_deg", "radius_deviation_m", "axial_deviation_m"),
}


def _fmt(metrics: dict[str, float], task: str) -> str:
    out = []
    for k in KEYS[task]:
        v = metrics.get(k, float("nan"))
        out.append(f"{k}={v * 1000:.0f}mm" if k.endswith("_m") else f"{k}={v:.1f}")
    return " ".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-t", "--task", required=True, choices=tuple(KEYS))
    ap.add_argument("--demo", type=int, default=0)
    ap.add_argument("--work", type=Path, default=Path("/tmp/d2f_articulated"))
    ap.add_argument(
        "--quick",
        action="store_true",
        help="the rigid fit, the baseline and the two combined variants only",
    )
    args = ap.parse_args()

    from strep.bench import methods as M
    from strep.bench.baselines import dream2flow as D
    from strep.bench.checks import Execution, check_task
    from strep.geometry.kabsch import kabsch
    from strep.world import load_truth

    root = args.work / f"{args.task}_d{args.demo}"
    case = M.prepare_case(root, args.task, variant=0, demo=args.demo, seed=0, reuse=None)
    grasp = M.shared_grasp(M.adapt_scene(case, "shared"))
    truth = load_truth(root)
    traj = np.asarray(truth.trajectory)
    P, V, _fps, win = M.dream2flow_particles(case)

    def held(T: np.ndarray) -> Execution:
        n = len(T)
        return Execution(np.arange(n) * 0.05, np.zeros((n, 7)), T, 0, n - 1, np.zeros(n, int))

    R, p = kabsch(np.broadcast_to(P[0], P.shape), P, (V & V[0]).astype(float))
    T_in = np.repeat(np.eye(4)[None], len(P), axis=0)
    T_in[:, :3, :3], T_in[:, :3, 3] = R, p
    truth_ok = check_task(truth, held(traj[win[0] : win[1] + 1]))
    fit_ok = check_task(truth, held(T_in @ traj[win[0]]))
    print(f"{args.task} demo {args.demo}, window {win}, {P.shape[1]} particles")
    for label, got in (("source demonstration (truth)", truth_ok), ("input, rigid fit", fit_ok)):
        print(f"| {label} | {got.success} | {_fmt(got.metrics, args.task)} | - | - |")
    both = {**D.VARIANTS["d2f-smooth-low"], **D.VARIANTS["d2f-full-rate"]}
    runs: list[tuple[str, dict]] = [("baseline", {})]
    if not args.quick:
        runs += [(name, dict(opts)) for name, opts in D.VARIANTS.items()]
        runs.append(("1000 LM iterations", {"iterations": 1000}))
    runs.append(("smooth-low + full-rate", both))
    runs.append(("orientation + smooth-low + full-rate", {**both, "orientation": True}))
    print("| planner | passes | metrics | mean particle error (mm) | CPU s |")
    print("| --- | --- | --- | --- | --- |")
    for i, (name, opts) in enumerate(runs):
        key = f"_probe_{i}"
        D.VARIANTS[key] = opts
        out = root / f"out_{i}"
        start = time.process_time()
        try:
            ex = M.run_method(
                "dream2flow", case, out, grasp=grasp, d2f_variant=key if opts else None
            )
        except M.MethodFailed as exc:
            print(f"| {name} | no plan: {exc} | | | |")
            continue
        finally:
            del D.VARIANTS[key]
        cpu = time.process_time() - start
        outcome = check_task(truth, ex)
        err = float(np.load(out / "trajectory.npz")["particle_error_m"]) * 1000
        print(
            f"| {name} | {outcome.success} | {_fmt(outcome.metrics, args.task)} "
            f"| {err:.1f} | {cpu:.1f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
