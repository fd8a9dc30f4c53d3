"""The benchmark's protocols, run as jobs through strep's batch executors.

Protocol I (paper Table I): five generated demonstrations per task, deployment reset to
the source configuration, the same grasp proposal for all three methods (each picks
between its two 180-deg twins by its own criterion). Protocol II (Table II): one
demonstration per task, five deployment configurations, our grasp grounding and
selection. Protocol III (Sec. IV.D): the three instruction-reuse cases.

A job is one case (world case + acquired skill) and runs every method of its protocol on
it, so the case is generated once. A trial succeeds when its task check passes and the
executed plan respects the robot checks (limits, self-collision, table) and collides with
no static body of the scene (:mod:`strep.bench.scene_collisions`).
"""

from __future__ import annotations

import shutil
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from strep.world import TASKS

REUSE_CASES = (
    ("apple_placement", "lemon"),
    ("table_wiping", "second_mark"),
    ("bottle_placement", "relaxed"),
)


@dataclass(frozen=True)
class CaseJob:
    """One case of one protocol and the methods to run on it."""

    protocol: str
    task: str
    demo: int
    variant: int
    reuse: str | None
    methods: tuple[str, ...]
    shared_grasp: bool
    work_dir: str
    seed: int = 0
    keep: bool = False
    physics: bool = False
    tracker: str = "dense"
    depth_model: str | None = None
    #: protocol I: which 180-deg twins of the shared proposal are offered (``select``:
    #: both, each method picks by its own criterion; ``plain`` / ``flipped``: one)
    twin: str = "select"
    #: the joint-space retreat fallback of plan assembly (off: the retreat ablation)
    joint_space_retreat: bool = True
    #: the ablation this job belongs to (None: the protocol's own run)
    ablation: str | None = None
    #: where the source flow comes from: the world's synthetic tracker model or the
    #: classical tracker on the rendered video (``strep.track``)
    flow: str = "synthetic"
    #: the oracle VLM's error level (:data:`strep.world.vlm_errors.VLM_LEVELS`)
    vlm_level: str = "exact"

    @property
    def name(self) -> str:
        extra = f"_{self.reuse}" if self.reuse else ""
        abl = f"_{self.ablation}" if self.ablation else ""
        vlm = f"_vlm-{self.vlm_level}" if self.vlm_level != "exact" else ""
        return f"{self.protocol}_{self.task}_d{self.demo}_v{self.variant}{extra}{abl}{vlm}"


@dataclass
class Trial:
    """The outcome of one method on one case."""

    protocol: str
    task: str
    demo: int
    variant: int
    reuse: str | None
    method: str
    success: bool
    reasons: list[str] = field(default_factory=list)
    metrics: dict[str, float] = field(default_factory=dict)
    seconds: float = 0.0
    #: the plan executed on the simulated Panda (``strep bench --physics``; strep.sim.bench)
    physics: dict[str, Any] | None = None
    #: why it failed: ``task`` (check failed), ``robot`` (limits, self-collision, table),
    #: ``collision`` (with the scene's static bodies), ``planning``
    #: (no task motion), ``approach`` / ``retreat`` (task motion found, its line not)
    failure: str | None = None
    #: what the method chose: grasp candidate, twin, the criterion's value per twin
    info: dict[str, Any] = field(default_factory=dict)
    ablation: str | None = None
    vlm_level: str = "exact"


#: Ablations of protocol I (each a full protocol I run with one thing changed):
#: the twin fixed to the plain or the flipped candidate, and no joint-space retreat.
ABLATIONS: dict[str, dict[str, Any]] = {
    "twin-plain": {"twin": "plain"},
    "twin-flipped": {"twin": "flipped"},
    "no-joint-retreat": {"joint_space_retreat": False},
}


def protocol_jobs(
    protocols: tuple[str, ...], work_dir: Path, *, demos: int, variants: int, tasks: tuple[str, ...]
) -> list[CaseJob]:
    """The jobs of the chosen protocols."""
    jobs: list[CaseJob] = []
    w = str(work_dir)
    if "I" in protocols:
        for task in tasks:
            for demo in range(demos):
                jobs.append(
                    CaseJob("I", task, demo, 0, None, ("strep", "novaflow", "dream2flow"), True, w)
                )
    if "II" in protocols:
        for task in tasks:
            for variant in range(1, variants + 1):
                jobs.append(CaseJob("II", task, 0, variant, None, ("strep",), False, w))
    if "III" in protocols:
        for task, reuse in REUSE_CASES:
            if task in tasks:
                jobs.append(CaseJob("III", task, 0, 0, reuse, ("strep",), False, w, keep=True))
    return jobs


def ablation_jobs(
    names: tuple[str, ...], work_dir: Path, *, demos: int, tasks: tuple[str, ...]
) -> list[CaseJob]:
    """Protocol I jobs of the named :data:`ABLATIONS` (all three methods)."""
    jobs: list[CaseJob] = []
    for name in names:
        if name not in ABLATIONS:
            raise ValueError(f"unknown ablation {name!r}; known: {', '.join(ABLATIONS)}")
        for job in protocol_jobs(("I",), work_dir, demos=demos, variants=0, tasks=tasks):
            jobs.append(CaseJob(**{**asdict(job), **ABLATIONS[name], "ablation": name}))
    return jobs


def run_case_job(job: CaseJob) -> list[dict[str, Any]]:
    """Prepare the case and run each method on it; JSON-safe trial records."""
    import time

    from strep.bench.checks import check_task
    from strep.bench.methods import (
        MethodFailed,
        adapt_scene,
        prepare_case,
        run_method,
        shared_grasp,
    )
    from strep.bench.robot_checks import check_robot, joint_margin_metrics
    from strep.bench.scene_collisions import check_scene_collisions
    from strep.world import load_truth

    root = Path(job.work_dir) / job.name
    if root.exists():
        shutil.rmtree(root)
    trials: list[Trial] = []

    def new_trial(method: str, reasons: list[str] | None = None) -> Trial:
        return Trial(
            job.protocol,
            job.task,
            job.demo,
            job.variant,
            job.reuse,
            method,
            False,
            list(reasons or []),
            ablation=job.ablation,
            vlm_level=job.vlm_level,
        )

    def failed_all(reason: str) -> list[dict[str, Any]]:
        out = []
        for m in job.methods:
            trial = new_trial(m, [reason])
            trial.failure = "planning"
            out.append(asdict(trial))
        return out

    try:
        case = prepare_case(
            root,
            job.task,
            variant=job.variant,
            demo=job.demo,
            seed=job.seed,
            reuse=job.reuse,
            flow=job.flow,
            tracker=job.tracker,
            depth_model=job.depth_model,
            vlm_level=job.vlm_level,
        )
        truth = load_truth(root)
        grasp = shared_grasp(adapt_scene(case, "shared"), job.twin) if job.shared_grasp else None
    except Exception as exc:  # a failed acquisition fails every method of the case
        return failed_all(f"case preparation failed: {type(exc).__name__}: {exc}")
    plan = None if job.joint_space_retreat else {"retreat_fallback_joint_space": False}
    for method in job.methods:
        start = time.perf_counter()
        trial = new_trial(method)
        try:
            ex = run_method(
                method, case, root / f"out_{method}", grasp=grasp, plots=job.keep, plan=plan
            )
            trial.info = dict(ex.info)
            outcome = check_task(truth, ex)
            robot = check_robot(ex.t, ex.q)
            scene = check_scene_collisions(
                truth, ex.t, ex.q, ex.T_world_obj, ex.grasp_index, ex.release_index
            )
            trial.success = outcome.success and robot.ok and scene.ok
            trial.reasons = outcome.reasons + robot.violations + scene.violations
            trial.metrics = dict(outcome.metrics)
            trial.metrics["max_velocity_ratio"] = robot.max_velocity_ratio
            trial.metrics.update(
                scene_robot_samples=float(scene.robot_samples),
                scene_object_samples=float(scene.object_samples),
                scene_max_penetration_m=scene.max_penetration_m,
            )
            trial.metrics.update(joint_margin_metrics(ex.q, ex.grasp_index, ex.release_index))
            if not outcome.success:
                trial.failure = "task"
            elif not robot.ok:
                trial.failure = "robot"
            elif not scene.ok:
                trial.failure = "collision"
            if job.physics:
                from strep.sim.bench import physical_trial

                trial.physics = physical_trial(
                    truth,
                    root / f"out_{method}",
                    kinematic_success=trial.success,
                    robot_violations=robot.violations,
                )
        except MethodFailed as exc:
            trial.reasons = [str(exc)]
            trial.failure = exc.failure
            trial.info = dict(exc.info)
        except Exception as exc:
            trial.reasons = [
                f"error: {type(exc).__name__}: {exc}",
                traceback.format_exc(limit=3).splitlines()[-1],
            ]
            trial.failure = "error"
        trial.seconds = time.perf_counter() - start
        trials.append(trial)
    if job.keep:
        plots = root / "out_strep" / "plots"
        if plots.is_dir():
            dest = Path(job.work_dir) / "reuse" / f"{job.task}_{job.reuse}"
            shutil.rmtree(dest, ignore_errors=True)
            shutil.copytree(plots, dest)
    shutil.rmtree(root, ignore_errors=True)
    return [asdict(t) for t in trials]


def run_bench(
    out_dir: Path,
    *,
    quick: bool = False,
    protocols: tuple[str, ...] = ("I", "II", "III"),
    executor: Any = "process",
    tasks: tuple[str, ...] = TASKS,
    progress: Any = None,
    physics: bool = False,
    tracker: str = "dense",
    depth_model: str | None = None,
    ablations: tuple[str, ...] = (),
    flow: str = "synthetic",
    vlm_levels: tuple[str, ...] = (),
) -> list[dict[str, Any]]:
    """Run the protocols and return every trial record (see :func:`run_case_job`).

    ``tracker`` / ``depth_model``: the source flows' tracker profile and depth error
    model (``strep.world.flow``), for every case.

    ``quick``: protocol I with one demonstration per task, protocol II with one
    deployment configuration, protocol III as in the full run. ``ablations``: names of
    :data:`ABLATIONS`, each a protocol I run with one thing changed. ``flow``: every
    case's source flow, ``synthetic`` or ``tracked`` (see :func:`prepare_case`). ``vlm_levels``:
    protocols I and II again with each named imperfect-VLM level (``exact`` is the run
    itself).
    ``physics``: every executed plan also runs on the simulated Panda
    (:mod:`strep.sim.bench`).
    """
    from strep.batch.executors import run_jobs

    work = out_dir / "work"
    work.mkdir(parents=True, exist_ok=True)
    jobs = protocol_jobs(
        protocols, out_dir, demos=1 if quick else 5, variants=1 if quick else 5, tasks=tasks
    )
    jobs += ablation_jobs(ablations, out_dir, demos=1 if quick else 5, tasks=tasks)
    for level in vlm_levels:
        if level == "exact":
            continue
        for job in protocol_jobs(
            tuple(p for p in protocols if p in ("I", "II")),
            out_dir,
            demos=1 if quick else 5,
            variants=1 if quick else 5,
            tasks=tasks,
        ):
            jobs.append(CaseJob(**{**asdict(job), "vlm_level": level}))
    jobs = [
        CaseJob(
            **{
                **asdict(j),
                "work_dir": str(work),
                "tracker": tracker,
                "depth_model": depth_model,
                "physics": physics,
                "flow": flow,
            }
        )
        for j in jobs
    ]
    results = run_jobs(jobs, run_case_job, executor=executor, retries=1, progress=progress)
    trials: list[dict[str, Any]] = []
    for job, res in zip(jobs, results, strict=True):
        if res.value is not None:
            trials.extend(res.value)
        else:
            for m in job.methods:
                trials.append(
                    asdict(
                        Trial(
                            job.protocol,
                            job.task,
                            job.demo,
                            job.variant,
                            job.reuse,
                            m,
                            False,
                            [f"job failed: {res.reason}"],
                            failure="error",
                            ablation=job.ablation,
                            vlm_level=job.vlm_level,
                        )
                    )
                )
    reuse = work / "reuse"
    if reuse.is_dir():
        shutil.rmtree(out_dir / "reuse", ignore_errors=True)
        shutil.move(str(reuse), out_dir / "reuse")
    shutil.rmtree(work, ignore_errors=True)
    return trials
