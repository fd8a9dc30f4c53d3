"""The benchmark's methods and runner, each seen failing where they must: a method given
an unreachable grasp produces no plan (and says so), a case that cannot be prepared fails
every method of its job, unknown ablations and twin policies are refused."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from strep.bench import methods
from strep.bench.methods import MethodFailed, classify_failure, prepare_case, run_method
from strep.bench.runner import (
    ABLATIONS,
    CaseJob,
    ablation_jobs,
    job_arms,
    preparation_failure,
    protocol_jobs,
    run_case_job,
    with_ablations,
)


@pytest.fixture(scope="module")
def apple_case(tmp_path_factory: pytest.TempPathFactory) -> methods.CaseDirs:
    root = tmp_path_factory.mktemp("bench") / "apple"
    return prepare_case(root, "apple_placement", variant=0, demo=0, seed=0, reuse=None)


def _unreachable(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every grounded grasp candidate moved 3 m away from the robot."""
    from strep.skill import load_binding, save_binding

    original = methods.adapt_scene

    def adapt_far(case: methods.CaseDirs, method: str) -> Path:
        scene = original(case, method)
        binding = load_binding(scene)
        for c in binding.grasp_candidates:
            if c.pose is not None:
                c.pose.position = [3.0, 3.0, 1.0]
        save_binding(binding, scene)
        return scene

    monkeypatch.setattr(methods, "adapt_scene", adapt_far)


def test_shared_grasp_offers_both_twins_of_one_proposal(apple_case: methods.CaseDirs) -> None:
    from strep.skill import load_binding

    scene = methods.adapt_scene(apple_case, "shared_test")
    cands = load_binding(scene).grasp_candidates
    twins = methods.shared_grasp(scene)
    assert len({cands[i].proposal for i in twins}) == 1
    assert sorted(cands[i].flipped for i in twins) == [False, True]
    (plain,) = methods.shared_grasp(scene, "plain")
    assert not cands[plain].flipped
    with pytest.raises(ValueError, match="twin policy"):
        methods.shared_grasp(scene, "both")


@pytest.mark.parametrize("method", ["dream2flow", "strep"])
def test_a_method_given_an_unreachable_grasp_fails(
    apple_case: methods.CaseDirs,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    method: str,
) -> None:
    twins = methods.shared_grasp(methods.adapt_scene(apple_case, "shared_test"))
    _unreachable(monkeypatch)
    with pytest.raises(MethodFailed) as err:
        run_method(method, apple_case, tmp_path / method, grasp=twins)
    assert err.value.failure == "planning"
    if method == "dream2flow":
        assert "no IK solution" in str(err.value)
    else:
        assert "no feasible plan" in str(err.value)
        assert set(err.value.info["twin_violations"]) == {"plain", "flipped"}


def test_dream2flow_picks_the_twin_with_the_lower_lm_cost(
    apple_case: methods.CaseDirs, tmp_path: Path
) -> None:
    twins = methods.shared_grasp(methods.adapt_scene(apple_case, "shared_test"))
    ex = run_method("dream2flow", apple_case, tmp_path / "d2f", grasp=twins)
    costs = ex.info["twin_costs"]
    assert ex.info["twin"] == min(costs, key=costs.get)
    assert ex.q.shape[1] == 7 and np.all(np.isfinite(ex.q))


def test_classify_failure() -> None:
    assert classify_failure("retreat: no straight TCP line is reachable") == "retreat"
    assert classify_failure("approach: no straight TCP line is reachable") == "approach"
    assert classify_failure("candidate 0: joint limits") == "planning"


def test_a_case_that_cannot_be_prepared_fails_every_method(tmp_path: Path) -> None:
    job = CaseJob("I", "no_such_task", 0, 0, None, ("strep", "dream2flow"), True, str(tmp_path))
    trials = run_case_job(job)
    assert [t["method"] for t in trials] == ["strep", "dream2flow"]
    assert all(not t["success"] and t["failure"] == "refused" for t in trials)  # input error
    assert "case preparation failed" in trials[0]["reasons"][0]
    json.dumps(trials)


@pytest.mark.parametrize(
    ("raised", "kind"),
    [("reply", "rejected"), ("input", "refused"), ("bug", "error")],
)
def test_a_methods_own_reply_rejected_is_not_an_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, raised: str, kind: str
) -> None:
    """Protocol II asks the VLM per method (its deploy reply): a reply rejected there, or
    an input check refusing it, is `rejected` / `refused` like at case preparation; only
    a bug is an `error`."""
    from strep.errors import StrepInputError
    from strep.vlm.errors import ReplyInvalid

    def failing(*args: object, **kwargs: object) -> None:
        if raised == "reply":
            raise ReplyInvalid("invalid deploy reply", ["grounding.target.point: outside"])
        if raised == "input":
            raise StrepInputError("no object under the cue")
        raise RuntimeError("boom")

    monkeypatch.setattr(methods, "run_method", failing)
    job = CaseJob("I", "apple_placement", 0, 0, None, ("strep",), True, str(tmp_path))
    (trial,) = run_case_job(job)
    assert trial["failure"] == kind, trial["reasons"]
    assert trial["reasons"][0].startswith(kind)


def test_a_runner_trial_records_the_twin_and_the_joint_margins(tmp_path: Path) -> None:
    job = CaseJob("I", "apple_placement", 0, 0, None, ("dream2flow",), True, str(tmp_path))
    (trial,) = run_case_job(CaseJob(**{**job.__dict__, "twin": "plain"}))
    assert trial["info"]["twin"] == "plain", trial["reasons"]
    assert set(trial["info"]["twin_costs"]) == {"plain"}
    assert 0.0 <= trial["metrics"]["joint7_margin_at_grasp_rad"] <= 2 * 2.9
    assert "scene_robot_samples" in trial["metrics"]
    json.dumps(trial)


def test_ablation_jobs() -> None:
    base = protocol_jobs(("I",), Path("w"), demos=2, variants=0, tasks=("bar_tapping",))
    jobs = ablation_jobs(tuple(ABLATIONS), Path("w"), demos=2, variants=1, tasks=("bar_tapping",))
    one = [j for j in jobs if j.protocol == "I"]
    two = [j for j in jobs if j.protocol == "II"]
    assert len(one) == len(base) and len(two) == 1
    assert all(not j.base and j.ablations == tuple(ABLATIONS) for j in one)
    assert set(two[0].ablations) == {n for n, a in ABLATIONS.items() if "II" in a.protocols}
    assert two[0].methods == ("strep",)
    assert len({j.name for j in jobs + base}) == len(jobs) + len(base)
    with pytest.raises(ValueError, match="unknown ablation"):
        ablation_jobs(("phases-off",), Path("w"), demos=1, tasks=("bar_tapping",))


def test_arms_of_a_job_with_ablations() -> None:
    (job,) = with_ablations(
        protocol_jobs(("I",), Path("w"), demos=1, variants=0, tasks=("bar_tapping",)),
        ("twin-plain", "phases-merged", "d2f-per-particle"),
    )
    arms = job_arms(job)
    assert [(a.method, a.ablation) for a in arms] == [
        ("strep", None),
        ("novaflow", None),
        ("dream2flow", None),
        ("strep", "twin-plain"),
        ("novaflow", "twin-plain"),
        ("dream2flow", "twin-plain"),
        ("strep", "phases-merged"),
        ("dream2flow", "d2f-per-particle"),
    ]
    assert arms[3].twin == "plain" and arms[6].skill == "phases-merged"
    assert arms[7].d2f == "d2f-per-particle" and arms[7].twin == "select"
    assert len({a.out_name for a in arms}) == len(arms)
    # protocol II runs strep's representation ablations only
    (job2,) = with_ablations(
        protocol_jobs(("II",), Path("w"), demos=1, variants=1, tasks=("bar_tapping",)),
        ("twin-plain", "target-ref-off", "d2f-orientation"),
    )
    assert [(a.method, a.ablation) for a in job_arms(job2)] == [
        ("strep", None),
        ("strep", "target-ref-off"),
    ]


def test_the_scene_term_ablation_changes_compiles_optimizer_only(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """``scene-term-off``: strep's arm carries the optimizer change, the method's own arm
    none, and compile receives it on top of the bench's lifted tracking tolerances."""
    (job,) = with_ablations(
        protocol_jobs(("II",), Path("w"), demos=1, variants=1, tasks=("drawer_matching",)),
        ("scene-term-off",),
    )
    own, abl = job_arms(job)
    assert (own.ablation, own.optimizer) == (None, ())
    assert (abl.method, abl.ablation) == ("strep", "scene-term-off")
    assert dict(abl.optimizer) == {"scene_collision": False}
    assert own.out_name != abl.out_name
    seen: list[dict] = []

    def fake_compile(skill, scene, out, *, settings, force):  # type: ignore[no-untyped-def]
        seen.append(settings["optimizer"])
        raise methods.PlanInfeasible("stop here")

    monkeypatch.setattr("strep.stages.compile.compile_skill", fake_compile)
    for optimizer in (None, dict(abl.optimizer)):
        with pytest.raises(MethodFailed):
            methods._compile(Path("s"), Path("d"), Path("/nonexistent/out"), optimizer=optimizer)
    assert seen[0] == methods.EXECUTE_ANYWAY
    assert seen[1] == {**methods.EXECUTE_ANYWAY, "scene_collision": False}


def test_preparation_failures_name_who_refused() -> None:
    from strep.errors import StrepInputError
    from strep.vlm.errors import ReplyInvalid

    assert preparation_failure(ReplyInvalid("bad reply", ["x"])) == "rejected"
    assert preparation_failure(StrepInputError("no object under the cue")) == "refused"
    assert preparation_failure(RuntimeError("boom")) == "planning"


@pytest.mark.slow
def test_every_ablation_runs_on_a_real_case(tmp_path: Path) -> None:
    """One protocol I bar-tapping case with every ablation: each arm yields a plan (or a
    named failure), the skill ablations say what they changed, the variants say what they
    are, and every trial of results.json says which twin it used and the joint-7 margin
    at the grasp."""
    from strep.bench.report import write_report

    (job,) = with_ablations(
        protocol_jobs(("I",), tmp_path, demos=1, variants=0, tasks=("bar_tapping",)),
        tuple(ABLATIONS),
    )
    write_report(tmp_path / "out", run_case_job(job), command="test")
    trials = json.loads((tmp_path / "out" / "results.json").read_text())
    for t in trials:
        margin = t["metrics"]["joint7_margin_at_grasp_rad"]
        assert 0.0 <= margin <= 2 * 2.9
        assert margin >= t["metrics"]["min_joint_margin_at_grasp_rad"]
        assert set(t["info"]["twin_costs"]) <= {"plain", "flipped"}
    by = {(t["method"], t["ablation"]): t for t in trials}
    assert len(by) == len(trials) == 3 + sum(len(a.methods) for a in ABLATIONS.values())
    for (method, name), t in by.items():
        assert t["failure"] in (None, "task", "collision", "robot"), (method, name, t["reasons"])
        assert t["info"]["twin"] in ("plain", "flipped")
        if name in ("twin-plain", "twin-flipped"):
            assert t["info"]["twin"] == name.split("-")[1]
    for name in ("phases-merged", "target-ref-off", "orientation-full", "orientation-free"):
        assert by[("strep", name)]["info"]["skill_changes"], name  # the bar skill changes
    assert by[("dream2flow", "d2f-orientation")]["info"]["variant"]["orientation"] is True
    assert by[("dream2flow", "d2f-per-particle")]["info"]["variant"]["residual"] == "per_particle"
    assert "variant" not in by[("dream2flow", None)]["info"]


def test_a_vlm_reply_rejected_by_validation_fails_every_arm_as_rejected(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The validation loop's rejection is recorded per trial with what was injected."""
    from strep.vlm.errors import ReplyInvalid

    def rejected(root: Path, task: str, **kw: object) -> methods.CaseDirs:
        root.mkdir(parents=True)
        injected = ["SourceReply: 1 cue pixel(s) missed"]
        (root / "truth.json").write_text(json.dumps({"demo_params": {"vlm_errors": injected}}))
        raise ReplyInvalid("source.json: invalid source reply", ["point outside box"])

    monkeypatch.setattr(methods, "prepare_case", rejected)
    job = CaseJob(
        "I",
        "apple_placement",
        0,
        0,
        None,
        ("strep", "novaflow"),
        True,
        str(tmp_path),
        vlm_level="severe",
    )
    trials = run_case_job(job)
    assert [t["failure"] for t in trials] == ["rejected", "rejected"]
    for t in trials:
        assert t["vlm"]["level"] == "severe"
        assert t["vlm"]["injected"] == ["SourceReply: 1 cue pixel(s) missed"]
        assert t["vlm"]["rejected"]["kind"] == "rejected"
        assert t["vlm"]["rejected"]["error"].startswith("ReplyInvalid: source.json")
    exact = run_case_job(CaseJob(**{**job.__dict__, "vlm_level": "exact"}))
    assert all(t["vlm"] is None for t in exact)  # the exact oracle carries no record


@pytest.mark.slow
def test_a_real_case_at_a_vlm_level_records_what_was_injected(tmp_path: Path) -> None:
    job = CaseJob(
        "II", "bar_tapping", 0, 1, None, ("strep",), False, str(tmp_path), vlm_level="severe"
    )
    (trial,) = run_case_job(job)
    assert trial["vlm_level"] == "severe" and trial["vlm"]["level"] == "severe"
    assert trial["vlm"]["injected"], "the severe level changes something in every case"
    assert trial["failure"] != "error", trial["reasons"]
    if trial["failure"] not in ("rejected", "refused"):  # acquired: its checks are recorded
        assert isinstance(trial["vlm"]["checks"], list)
