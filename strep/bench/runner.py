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
from typing import TYPE_CHECKING, Any

from strep.world import TASKS

if TYPE_CHECKING:
    from strep.bench.checks import Execution
    from strep.bench.methods import CaseDirs, MethodFailed
    from strep.world.truth import WorldTruth

#: A prepared case: its folders, the world truth, the shared grasp's adapted scene or None
Prepared = tuple["CaseDirs", "WorldTruth", "Path | None"]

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
    #: names of :data:`ABLATIONS` run on the same prepared case after the job's own
    #: methods (one case generation and acquisition for all of them)
    ablations: tuple[str, ...] = ()
    #: whether the job's own methods run (False: only its ``ablations``)
    base: bool = True

    @property
    def name(self) -> str:
        extra = f"_{self.reuse}" if self.reuse else ""
        abl = f"_{self.ablation}" if self.ablation else ""
        if not self.base and self.ablations:
            abl += "_ablations"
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
    #: imperfect-VLM levels only: ``level``, ``injected`` (what the error model changed in
    #: the replies, in words) and ``rejected`` (when the pipeline refused the case:
    #: ``kind`` ``rejected`` by the reply validation or ``refused`` by another input check)
    vlm: dict[str, Any] | None = None


ALL_METHODS = ("strep", "novaflow", "dream2flow")


@dataclass(frozen=True)
class Ablation:
    """One thing changed in a protocol run, for the methods it concerns.

    ``twin``: the twin policy of the shared grasp (protocol I); ``joint_space_retreat``:
    plan assembly's joint-space retreat fallback; ``skill``: a representation ablation of
    strep (:data:`strep.bench.ablations.SKILL_ABLATIONS`); ``d2f``: a Dream2Flow-style
    variant (:data:`strep.bench.baselines.dream2flow.VARIANTS`) -- a variant, never the
    baseline's own row; ``optimizer``: compile's optimizer settings changed (flat keys of
    :mod:`strep.optimize.settings`, on top of the bench's lifted tracking tolerances);
    ``protocols``: where it runs.
    """

    methods: tuple[str, ...]
    what: str
    twin: str = "select"
    joint_space_retreat: bool = True
    skill: str | None = None
    d2f: str | None = None
    protocols: tuple[str, ...] = ("I",)
    optimizer: tuple[tuple[str, Any], ...] = ()


#: The bench's ablations (``strep bench -a NAME``), each a protocol run with one thing changed.
ABLATIONS: dict[str, Ablation] = {
    "twin-plain": Ablation(ALL_METHODS, "only the plain twin of the shared grasp", twin="plain"),
    "twin-flipped": Ablation(
        ALL_METHODS, "only the flipped (180 deg) twin of the shared grasp", twin="flipped"
    ),
    "no-joint-retreat": Ablation(
        ALL_METHODS, "no joint-space retreat fallback", joint_space_retreat=False
    ),
    "phases-merged": Ablation(
        ("strep",),
        "one phase over the whole window, the main phase's policies",
        skill="phases-merged",
        protocols=("I", "II"),
    ),
    "target-ref-off": Ablation(
        ("strep",),
        "target-referenced phases as phase_initial (pure video retargeting)",
        skill="target-ref-off",
        protocols=("I", "II"),
    ),
    "orientation-full": Ablation(
        ("strep",),
        "every retain_video phase full_tracking",
        skill="orientation-full",
        protocols=("I", "II"),
    ),
    "orientation-free": Ablation(
        ("strep",),
        "every retain_video phase free",
        skill="orientation-free",
        protocols=("I", "II"),
    ),
    "scene-term-off": Ablation(
        ("strep",),
        "compile's scene-collision term off (the bench's exact-mesh scene check unchanged)",
        optimizer=(("scene_collision", False),),
        protocols=("I", "II"),
    ),
    "d2f-per-particle": Ablation(
        ("dream2flow",),
        "per-particle residuals instead of one scalar mean",
        d2f="d2f-per-particle",
    ),
    "d2f-orientation": Ablation(
        ("dream2flow",), "an orientation term (Kabsch rotation of the flow)", d2f="d2f-orientation"
    ),
    "d2f-smooth-low": Ablation(
        ("dream2flow",), "smoothness weight 1 instead of 10", d2f="d2f-smooth-low"
    ),
    "d2f-full-rate": Ablation(
        ("dream2flow",), "every frame instead of 50 subsampled steps", d2f="d2f-full-rate"
    ),
    "d2f-orientation-dense": Ablation(
        ("dream2flow",),
        "the orientation term, smoothness weight 1 and every frame, together",
        d2f="d2f-orientation-dense",
    ),
}


@dataclass(frozen=True)
class Arm:
    """One method run on a prepared case, with the settings of its ablation (if any)."""

    method: str
    ablation: str | None = None
    twin: str = "select"
    joint_space_retreat: bool = True
    skill: str | None = None
    d2f: str | None = None
    optimizer: tuple[tuple[str, Any], ...] = ()

    @property
    def out_name(self) -> str:
        return f"out_{self.method}" + (f"_{self.ablation}" if self.ablation else "")


def job_arms(job: CaseJob) -> list[Arm]:
    """The job's own methods (with its twin and retreat settings), then each ablation's."""
    arms: list[Arm] = []
    if job.base:
        own = ABLATIONS.get(job.ablation) if job.ablation else None
        for m in job.methods:
            arms.append(
                Arm(
                    m,
                    job.ablation,
                    job.twin,
                    job.joint_space_retreat,
                    own.skill if own is not None and m in own.methods else None,
                    own.d2f if own is not None and m in own.methods else None,
                    own.optimizer if own is not None and m in own.methods else (),
                )
            )
    for name in job.ablations:
        abl = ABLATIONS[name]
        for m in abl.methods:
            if m in job.methods or not job.base:
                arms.append(
                    Arm(
                        m,
                        name,
                        abl.twin,
                        abl.joint_space_retreat,
                        abl.skill,
                        abl.d2f,
                        abl.optimizer,
                    )
                )
    return arms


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
    names: tuple[str, ...],
    work_dir: Path,
    *,
    demos: int,
    tasks: tuple[str, ...],
    variants: int = 5,
    protocols: tuple[str, ...] = ("I", "II"),
) -> list[CaseJob]:
    """Jobs running only the named :data:`ABLATIONS` (``base=False``): one job per case
    of each protocol (of ``protocols``) some of the names run in."""
    for name in names:
        if name not in ABLATIONS:
            raise ValueError(f"unknown ablation {name!r}; known: {', '.join(ABLATIONS)}")
    jobs: list[CaseJob] = []
    for proto in ("I", "II"):
        here = tuple(n for n in names if proto in ABLATIONS[n].protocols)
        if not here or proto not in protocols:
            continue
        for job in protocol_jobs((proto,), work_dir, demos=demos, variants=variants, tasks=tasks):
            methods = tuple(m for m in ALL_METHODS if any(m in ABLATIONS[n].methods for n in here))
            jobs.append(
                CaseJob(**{**asdict(job), "methods": methods, "ablations": here, "base": False})
            )
    return jobs


def with_ablations(jobs: list[CaseJob], names: tuple[str, ...]) -> list[CaseJob]:
    """``jobs`` with the named ablations attached to every protocol job they run in."""
    out = []
    for job in jobs:
        here = tuple(n for n in names if job.protocol in ABLATIONS[n].protocols)
        out.append(CaseJob(**{**asdict(job), "ablations": job.ablations + here}) if here else job)
    return out


def _vlm_record(root: Path, level: str) -> dict[str, Any]:
    """What the imperfect VLM changed in this case's replies (from its truth.json)."""
    import json

    record: dict[str, Any] = {"level": level, "injected": []}
    try:
        truth = json.loads((root / "truth.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return record
    record["injected"] = list((truth.get("demo_params") or {}).get("vlm_errors") or [])
    return record


def _vlm_corrected(skill_dir: Path) -> list[str]:
    """What acquire's checks against the recovered motion changed in the reply (the
    skill's ``provenance.motion.vlm_checks``: a moved boundary, or one kept mid-motion)."""
    from strep.skill import load_skill

    try:
        motion = load_skill(skill_dir).skill.provenance.motion or {}
    except Exception:  # a missing or broken skill has no record to give
        return []
    return [str(w) for w in motion.get("vlm_checks") or []]


def preparation_failure(exc: BaseException) -> str:
    """The failure kind of a case that could not be prepared: ``rejected`` (the validation
    loop rejected a VLM reply), ``refused`` (another input check of acquire or adapt
    refused it, e.g. a cue that grounds nothing), ``planning`` otherwise."""
    from strep.errors import StrepInputError
    from strep.vlm.errors import ReplyInvalid

    if isinstance(exc, ReplyInvalid):
        return "rejected"
    if isinstance(exc, StrepInputError):
        return "refused"
    return "planning"


def _new_trial(
    job: CaseJob, arm: Arm, vlm: dict[str, Any], reasons: list[str] | None = None
) -> Trial:
    """A failed trial of ``arm`` on the job's case (``vlm``: the case's VLM record, copied
    into the trial at imperfect-VLM levels)."""
    trial = Trial(
        job.protocol,
        job.task,
        job.demo,
        job.variant,
        job.reuse,
        arm.method,
        False,
        list(reasons or []),
        ablation=arm.ablation,
        vlm_level=job.vlm_level,
    )
    if job.vlm_level != "exact":
        trial.vlm = dict(vlm)
    return trial


def _failed_all(
    job: CaseJob, arms: list[Arm], vlm: dict[str, Any], reason: str, kind: str
) -> list[dict[str, Any]]:
    """Every arm's record for a case that could not be prepared, failed for ``reason``."""
    out = []
    for arm in arms:
        trial = _new_trial(job, arm, vlm, [reason])
        trial.failure = kind
        out.append(asdict(trial))
    return out


def _prepare_job_case(job: CaseJob, root: Path, vlm: dict[str, Any]) -> Prepared:
    """The job's case under ``root``: (case dirs, world truth, the shared grasp's adapted
    scene or None). At imperfect-VLM levels ``vlm`` is updated in place with what the
    error model injected (even when preparation fails) and what acquire corrected."""
    from strep.bench.methods import adapt_scene, prepare_case
    from strep.world import load_truth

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
    finally:
        if job.vlm_level != "exact":
            vlm.update(_vlm_record(root, job.vlm_level))
    if job.vlm_level != "exact":
        vlm["checks"] = _vlm_corrected(case.skill)
    truth = load_truth(root)
    shared_scene = adapt_scene(case, "shared") if job.shared_grasp else None
    return case, truth, shared_scene


def _arm_grasp(
    shared_scene: Path | None, arm: Arm, grasps: dict[str, tuple[int, ...] | MethodFailed]
) -> tuple[int, ...] | None:
    """The shared grasp proposal for the arm's twin policy (None without a shared
    grasp), computed once per twin policy and kept in ``grasps``; raises the proposal's
    :class:`~strep.bench.methods.MethodFailed` for every arm that needs it."""
    from strep.bench.methods import MethodFailed, shared_grasp

    if shared_scene is None:
        return None
    if arm.twin not in grasps:
        try:
            grasps[arm.twin] = shared_grasp(shared_scene, arm.twin)
        except MethodFailed as exc:
            grasps[arm.twin] = exc
    got = grasps[arm.twin]
    if isinstance(got, MethodFailed):
        raise got
    return got


def _score_execution(trial: Trial, truth: WorldTruth, ex: Execution) -> list[str]:
    """Judge the execution ``ex`` into ``trial``: the task check, the robot checks and the
    scene collisions (success, reasons, metrics, failure kind); returns the robot checks'
    violations."""
    from strep.bench.checks import check_task
    from strep.bench.robot_checks import check_robot, joint_margin_metrics
    from strep.bench.scene_collisions import check_scene_collisions

    outcome = check_task(truth, ex)
    robot = check_robot(ex.t, ex.q)
    scene = check_scene_collisions(
        truth,
        ex.t,
        ex.q,
        ex.T_world_obj,
        ex.grasp_index,
        ex.release_index,
        open_m=ex.gripper_open_m,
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
    return robot.violations


def _record_error(trial: Trial, exc: Exception) -> None:
    """An arm's unexpected exception into ``trial``: ``rejected`` / ``refused`` for a
    method's own VLM reply or input check (protocol II's deploy reply), else ``error``
    with the last traceback line."""
    kind = preparation_failure(exc)
    if kind in ("rejected", "refused"):
        trial.reasons = [f"{kind}: {type(exc).__name__}: {exc}"]
        trial.failure = kind
    else:
        trial.reasons = [
            f"error: {type(exc).__name__}: {exc}",
            traceback.format_exc(limit=3).splitlines()[-1],
        ]
        trial.failure = "error"


def _run_arm(
    job: CaseJob,
    arm: Arm,
    prepared: Prepared,
    root: Path,
    grasps: dict[str, tuple[int, ...] | MethodFailed],
    vlm: dict[str, Any],
) -> Trial:
    """Run one arm on the prepared case (``prepared``: :func:`_prepare_job_case`'s value),
    judge it and (``job.physics``) execute it on the simulated Panda; a failure is a
    trial with its reasons and kind, never an exception."""
    import time

    from strep.bench.methods import MethodFailed, run_method

    case, truth, shared_scene = prepared
    start = time.perf_counter()
    trial = _new_trial(job, arm, vlm)
    plan = None if arm.joint_space_retreat else {"retreat_fallback_joint_space": False}
    try:
        grasp = _arm_grasp(shared_scene, arm, grasps)
        ex = run_method(
            arm.method,
            case,
            root / arm.out_name,
            grasp=grasp,
            plots=job.keep and arm.ablation is None,
            plan=plan,
            skill_ablation=arm.skill,
            d2f_variant=arm.d2f,
            optimizer=dict(arm.optimizer) or None,
        )
        trial.info = dict(ex.info)
        if arm.optimizer:
            trial.info["optimizer"] = dict(arm.optimizer)
        robot_violations = _score_execution(trial, truth, ex)
        if job.physics:
            from strep.sim.bench import physical_trial

            trial.physics = physical_trial(
                truth,
                root / arm.out_name,
                kinematic_success=trial.success,
                robot_violations=robot_violations,
            )
    except MethodFailed as exc:
        trial.reasons = [str(exc)]
        trial.failure = exc.failure
        trial.info = dict(exc.info)
    except Exception as exc:
        _record_error(trial, exc)
    trial.seconds = time.perf_counter() - start
    return trial


def _keep_reuse_plots(job: CaseJob, root: Path) -> None:
    """Copy strep's plots of a protocol III case to ``work_dir/reuse/TASK_REUSE``."""
    plots = root / "out_strep" / "plots"
    if plots.is_dir():
        dest = Path(job.work_dir) / "reuse" / f"{job.task}_{job.reuse}"
        shutil.rmtree(dest, ignore_errors=True)
        shutil.copytree(plots, dest)


def run_case_job(job: CaseJob) -> list[dict[str, Any]]:
    """Prepare the case and run each arm (:func:`job_arms`) on it; JSON-safe trial records."""
    root = Path(job.work_dir) / job.name
    if root.exists():
        shutil.rmtree(root)
    arms = job_arms(job)
    vlm: dict[str, Any] = {"level": job.vlm_level, "injected": []}
    try:
        prepared = _prepare_job_case(job, root, vlm)
    except Exception as exc:  # a failed acquisition or adaptation fails every arm of the case
        kind = preparation_failure(exc)
        if job.vlm_level != "exact":
            vlm["rejected"] = {"kind": kind, "error": f"{type(exc).__name__}: {exc}"[:600]}
        return _failed_all(
            job, arms, vlm, f"case preparation failed: {type(exc).__name__}: {exc}", kind
        )
    grasps: dict[str, tuple[int, ...] | MethodFailed] = {}
    trials = [_run_arm(job, arm, prepared, root, grasps, vlm) for arm in arms]
    if job.keep:
        _keep_reuse_plots(job, root)
    shutil.rmtree(root, ignore_errors=True)
    return [asdict(t) for t in trials]


def bench_jobs(
    out_dir: Path,
    *,
    quick: bool = False,
    protocols: tuple[str, ...] = ("I", "II", "III"),
    tasks: tuple[str, ...] = TASKS,
    ablations: tuple[str, ...] = (),
    vlm_levels: tuple[str, ...] = (),
    vlm_only: bool = False,
    methods: tuple[str, ...] | None = None,
    demos: int | None = None,
) -> list[CaseJob]:
    """The jobs of a bench run (the arguments as :func:`run_bench`'s)."""
    n_demos, variants = (1, 1) if quick else (5, 5)
    if demos is not None:
        n_demos = demos
    jobs = with_ablations(
        protocol_jobs(protocols, out_dir, demos=n_demos, variants=variants, tasks=tasks),
        ablations,
    )
    # ablations of a protocol not run here get jobs of their own (no base methods)
    missing = tuple(p for p in ("I", "II") if p not in protocols)
    jobs += ablation_jobs(
        ablations, out_dir, demos=n_demos, variants=variants, tasks=tasks, protocols=missing
    )
    if vlm_only:
        jobs = []
    for level in vlm_levels:
        if level == "exact":
            continue
        for job in protocol_jobs(
            tuple(p for p in protocols if p in ("I", "II")),
            out_dir,
            demos=n_demos,
            variants=variants,
            tasks=tasks,
        ):
            jobs.append(CaseJob(**{**asdict(job), "vlm_level": level}))
    if methods is not None:  # protocol I's own methods; other protocols run strep alone
        jobs = [
            CaseJob(**{**asdict(j), "methods": tuple(m for m in j.methods if m in methods)})
            if j.protocol == "I"
            else j
            for j in jobs
        ]
    return jobs


def _job_failed_trials(job: CaseJob, reason: str | None) -> list[dict[str, Any]]:
    """Every arm's record of a job the executor could not run (``reason``: why)."""
    return [
        asdict(
            Trial(
                job.protocol,
                job.task,
                job.demo,
                job.variant,
                job.reuse,
                arm.method,
                False,
                [f"job failed: {reason}"],
                failure="error",
                ablation=arm.ablation,
                vlm_level=job.vlm_level,
            )
        )
        for arm in job_arms(job)
    ]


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
    vlm_only: bool = False,
    methods: tuple[str, ...] | None = None,
    demos: int | None = None,
) -> list[dict[str, Any]]:
    """Run the protocols and return every trial record (see :func:`run_case_job`).

    ``tracker`` / ``depth_model``: the source flows' tracker profile and depth error
    model (``strep.world.flow``), for every case.

    ``quick``: protocol I with one demonstration per task, protocol II with one
    deployment configuration, protocol III as in the full run. ``ablations``: names of
    :data:`ABLATIONS`, each a run of its protocols with one thing changed, attached to
    the protocol's own jobs (one case preparation for the protocol and its ablations).
    ``flow``: every case's source flow, ``synthetic`` or ``tracked`` (see
    :func:`prepare_case`). ``vlm_levels``: protocols I and II again with each named
    imperfect-VLM level (``exact`` is the run itself); ``vlm_only``: only those runs.
    ``methods``: protocol I with only these methods; ``demos``: protocol I with the first
    ``demos`` demonstrations per task.
    ``physics``: every executed plan also runs on the simulated Panda
    (:mod:`strep.sim.bench`).
    """
    from strep.batch.executors import run_jobs

    work = out_dir / "work"
    work.mkdir(parents=True, exist_ok=True)
    jobs = bench_jobs(
        out_dir,
        quick=quick,
        protocols=protocols,
        tasks=tasks,
        ablations=ablations,
        vlm_levels=vlm_levels,
        vlm_only=vlm_only,
        methods=methods,
        demos=demos,
    )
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
            trials.extend(_job_failed_trials(job, res.reason))
    reuse = work / "reuse"
    if reuse.is_dir():
        shutil.rmtree(out_dir / "reuse", ignore_errors=True)
        shutil.move(str(reuse), out_dir / "reuse")
    shutil.rmtree(work, ignore_errors=True)
    return trials
