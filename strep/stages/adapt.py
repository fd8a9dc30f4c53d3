"""Stage 2, ``strep adapt``: a skill + a deployment scene -> ``deployment.yaml`` (phi^d, G^d).

Pipeline: the deployment prompt (deployment image, instruction, the skill's phi^s) -> a
validated ``DeployReply`` compatible with the skill (same geometry type and phases; only
orientation policies may change, paper Sec. III.B) -> the grasp prompt -> a validated
``GraspReply`` -> deployment grounding: the target Gamma_g^d (for ``full_6D_pose`` by
registration with the source target, whose cue is in the skill's
``source/vlm/source.json``), the deployment object frame T^d(0) and the grasp candidates
->
a :class:`DeploymentBinding` (:func:`bind`, a value; nothing is written). :func:`adapt`
(``strep adapt``) then writes it to ``DEPLOY_SCENE/deployment.yaml`` atomically; ``strep
compile`` keeps it in its output directory instead. The instruction is ``-i`` if given,
else the scene's ``instruction.txt``, else the skill's own instruction.

T^d(0) is the source object frame carried over by the object's source->deployment
registration, so object axes keep their meaning (SPEC section 2). When the deployment
reply names another manipulated object than the skill's (manipulated-object selection,
paper Sec. IV.D: "place the lemon" with an apple skill), there is nothing to register:
T^d(0) is that object's own frame (cloud centroid, world-parallel axes), i.e. its
"up" is the world's up at the start of the deployment.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from strep.errors import StrepInputError
from strep.skill.models import (
    BINDING_FORMAT_VERSION,
    DeploymentBinding,
    DeployPhase,
    DeployReply,
    GraspReply,
    Provenance,
    Skill,
    SkillRef,
    SourceReply,
)
from strep.vlm.session import (
    VLMOptions,
    ask,
    load_scene_input,
    now_iso,
    resolve_instruction,
    scene_png,
)
from strep.vocab import MotionSource

BINDING_FILE = "deployment.yaml"


@dataclass(frozen=True)
class AdaptResult:
    """What ``bind`` made: the binding, where it was written (None: not saved), and how
    the replies came."""

    path: Path | None
    binding: DeploymentBinding
    deploy_origin: str
    grasps_origin: str
    attempts: dict[str, int]
    object_frame: str


def source_reply_of(skill_dir: Path) -> SourceReply:
    """The source reply the skill was acquired with (``source/vlm/source.json``)."""
    from strep.skill import SkillValidationError, validate_reply

    path = skill_dir / "source" / "vlm" / "source.json"
    if not path.is_file():
        raise StrepInputError(
            f"{path}: missing; the skill's source grounding is needed to register the "
            "deployment scene (re-acquire the skill)"
        )
    try:
        return validate_reply("source", path.read_bytes(), origin=str(path))
    except SkillValidationError as exc:
        raise StrepInputError(str(exc)) from None


def same_object(source_label: str, deploy_label: str) -> bool:
    """Whether the deployment reply names the skill's manipulated object (by label)."""
    return " ".join(source_label.lower().split()) == " ".join(deploy_label.lower().split())


def resolved_phases(skill: Skill, reply: DeployReply) -> list[DeployPhase]:
    """phi^d's phases: every skill phase in order, retain_video ones with their policy c_k^d
    (the reply's, or the skill's when the reply leaves it out)."""
    given = {p.name: p.orientation for p in reply.phases}
    out = []
    for phase in skill.phases:
        if phase.motion is MotionSource.retain_video:
            policy = given.get(phase.name)
            chosen = policy if policy is not None else phase.orientation
            out.append(DeployPhase(name=phase.name, orientation=chosen))
        else:
            out.append(DeployPhase(name=phase.name))
    return out


def adapt(
    skill_dir: str | Path,
    deploy_scene: str | Path,
    *,
    instruction: str | None = None,
    vlm: VLMOptions | None = None,
) -> AdaptResult:
    """Adapt the skill in ``skill_dir`` to ``deploy_scene``; writes ``deployment.yaml`` there."""
    from dataclasses import replace

    from strep.skill import save_binding

    result = bind(skill_dir, deploy_scene, instruction=instruction, vlm=vlm)
    path = Path(deploy_scene) / BINDING_FILE
    save_binding(result.binding, path)
    return replace(result, path=path)


def bind(
    skill_dir: str | Path,
    deploy_scene: str | Path,
    *,
    instruction: str | None = None,
    vlm: VLMOptions | None = None,
    prefetch: bool = False,
) -> AdaptResult:
    """The deployment binding of the skill in ``skill_dir`` for ``deploy_scene``, as a
    value (``path`` None): nothing is written (except live replies with ``--record``).

    ``prefetch`` (a compile's adapt): a forked child computes, as soon as their inputs
    are known, the registration's deployment normals, the deployment object cloud, the
    grasp candidates and the occupancy the compile's ground stage needs next
    (:mod:`strep.grounding.prefetch`; the binding is the same, bit for bit)."""
    from strep.geometry.target import matrix_to_pose
    from strep.grounding import source_cache
    from strep.grounding.memo import keep_only
    from strep.skill import load_skill

    options = vlm if vlm is not None else VLMOptions()
    root = Path(skill_dir)
    loaded = load_skill(root, strict=True)
    skill = loaded.skill
    src_reply = source_reply_of(root)
    src_scene = load_scene_input(root / "source", role="skill source")
    keep_only(src_scene)  # grounding results of earlier deployments go, the source's stay
    restored = source_cache.restore(root, src_scene)  # the source's, from an earlier adapt
    dep_dir = Path(deploy_scene)
    scene = load_scene_input(dep_dir, role="deployment")
    text = resolve_instruction(instruction, scene, fallback=skill.instruction)
    client = options.client(dep_dir)
    replies = _ask_replies(client, options, skill, text, scene, dep_dir)
    target, obj, how, candidates = _ground_deployment(
        skill,
        src_scene,
        src_reply,
        scene,
        replies.deploy.model,
        replies.grasps.model,
        prefetch=prefetch,
    )
    target, checks = _checked_axis(
        root, skill, src_scene, src_reply, scene, replies.deploy.model, target, obj.registration
    )
    source_cache.store(root, src_scene, restored)
    binding = DeploymentBinding(
        strep=BINDING_FORMAT_VERSION,
        skill=SkillRef(name=skill.name, version=skill.version, sha256=loaded.sha256),
        instruction=text,
        geometry=skill.geometry,
        phases=resolved_phases(skill, replies.deploy.model),
        grounding=replies.deploy.model.grounding,
        grasps=replies.grasps.model,
        target=target.to_model(),
        object_pose=matrix_to_pose(obj.T_world_obj),
        grasp_candidates=[c.to_record() for c in candidates],
        provenance=Provenance(
            created=now_iso(), vlm=client.model, prompts=replies.prompts, grounding=checks or None
        ),
    )
    return AdaptResult(
        path=None,
        binding=binding,
        deploy_origin=replies.deploy.origin,
        grasps_origin=replies.grasps.origin,
        attempts={"deploy": replies.deploy.attempts, "grasps": replies.grasps.attempts},
        object_frame=how,
    )


@dataclass(frozen=True)
class _Replies:
    """The validated deployment and grasp replies and the prompts' template -> sha256."""

    deploy: Any
    grasps: Any
    prompts: dict[str, str]


def _ask_replies(
    client: Any, options: VLMOptions, skill: Skill, text: str, scene: Any, dep_dir: Path
) -> _Replies:
    """The deployment prompt, then the grasp prompt (it names the manipulated object)."""
    from strep.vlm.prompts import render_deploy, render_grasps
    from strep.vlm.validation import ReplyContext

    size = (scene.camera.width, scene.camera.height)
    image = scene_png(scene)
    deploy_prompt = render_deploy(instruction=text, image_size=size, skill=skill)
    got_d = ask(
        client,
        deploy_prompt,
        [image],
        ReplyContext(image_size=size, skill=skill),
        options=options,
        scene_dir=dep_dir,
    )
    assert isinstance(got_d.model, DeployReply)
    manipulated = got_d.model.grounding.manipulated
    grasp_prompt = render_grasps(
        instruction=text,
        image_size=size,
        manipulated_label=manipulated.label,
        manipulated_box=list(manipulated.box),
    )
    got_g = ask(
        client,
        grasp_prompt,
        [image],
        ReplyContext(image_size=size),
        options=options,
        scene_dir=dep_dir,
    )
    assert isinstance(got_g.model, GraspReply)
    prompts = {
        deploy_prompt.template: deploy_prompt.sha256,
        grasp_prompt.template: grasp_prompt.sha256,
    }
    return _Replies(deploy=got_d, grasps=got_g, prompts=prompts)


def _ground_deployment(
    skill: Skill,
    src_scene: Any,
    src_reply: SourceReply,
    scene: Any,
    reply: DeployReply,
    grasps: GraspReply,
    *,
    prefetch: bool = False,
) -> tuple[Any, Any, str, list[Any]]:
    """(target Gamma_g^d, object frame T^d(0), how the frame was found, grasp candidates);
    with ``prefetch`` the prefetch child is started once the target is grounded."""
    from strep.grounding import (
        deployment_object_frame,
        grasp_candidates,
        ground_deployment_target,
        object_frame,
    )

    manipulated = reply.grounding.manipulated
    target = ground_deployment_target(
        src_scene, src_reply.grounding.target, scene, reply.grounding.target, skill.geometry
    )
    if prefetch:
        _start_prefetch(scene, manipulated, skill.geometry, target, grasps)
    if same_object(src_reply.grounding.manipulated.label, manipulated.label):
        obj = deployment_object_frame(
            src_scene, src_reply.grounding.manipulated, scene, manipulated
        )
        how = "source frame carried over by registration"
    else:  # another object (paper Sec. IV.D): no registration, its own frame at deployment
        obj = object_frame(scene, manipulated)
        skill_object = src_reply.grounding.manipulated.label
        how = f"own frame of the {manipulated.label} (the skill moved the {skill_object})"
    return target, obj, how, grasp_candidates(scene, grasps, obj.mask)


def _start_prefetch(scene: Any, cue: Any, geometry: Any, target: Any, grasps: Any) -> None:
    """Start the deployment side's prefetch child (:mod:`strep.grounding.prefetch`: the
    registration's normals, the object cloud, the grasp candidates of the ``grasps``
    reply, the ground stage's occupancy) from what is
    known now, the inputs those steps compute again (memoized, bit for bit): the
    manipulated object's segment (the object frame's own segmentation then finds it),
    the table plane and the target's contact plane. A failure here is left to the steps
    that follow (they raise it as without a prefetch)."""
    from strep.grounding import prefetch
    from strep.grounding.errors import GroundingError
    from strep.grounding.occupancy import contact_planes
    from strep.grounding.segment import segment_object
    from strep.grounding.table import table_plane

    name = f"deployment manipulated.box ({cue.label!r})"
    try:
        mask = segment_object(scene, cue.box, point=cue.point, cue=name)
        table = table_plane(scene)
    except GroundingError:
        return
    planes = contact_planes(geometry, target.to_model(), table)
    prefetch.start_deployment(scene, mask=mask, table=table, contact_planes=planes, grasps=grasps)


def _checked_axis(
    root: Path,
    skill: Skill,
    src_scene: Any,
    src_reply: SourceReply,
    scene: Any,
    reply: DeployReply,
    target: Any,
    carried: Any = None,
) -> tuple[Any, list[str]]:
    """An articulated skill's deployment axis Gamma_g^d (from the deployment cue pixels)
    against the skill's source axis carried over by a registration of the hinged
    structure: :func:`strep.motion.hinge_check.check_deployment_axis`. ``carried`` is
    the manipulated part's registration (the object frame's; None when the deployment
    names another object). The part turns about the hinge, and a rotation about the
    hinge maps the hinge onto itself, so the part's registration carries the source
    axis direction as the hinged body's does, whatever the part's opening in either
    scene; without it the hinged body (the target's box in both scenes) is registered
    (:func:`_hinged_body_registration`). Returns the target to use and what the check
    found, in words."""
    from dataclasses import replace

    import numpy as np

    from strep.skill.geometries import get as get_geometry

    dep_cue = reply.grounding.target
    if target.direction is None or not get_geometry(skill.geometry).articulated:
        return target, []
    from strep.geometry.target import Target
    from strep.grounding.errors import GroundingError
    from strep.motion.diagnosis import phase_tolerances
    from strep.motion.hinge_check import check_deployment_axis
    from strep.optimize.settings import OptimizerSettings

    label = f"{dep_cue.label!r} axis"
    try:
        reg = carried
        if reg is None:
            reg = _hinged_body_registration(src_scene, src_reply, scene, reply)
        with np.load(root / "trajectory.npz", allow_pickle=False) as z:
            poses = np.asarray(z["poses"], dtype=float)
            points_obj = np.asarray(z["points_obj"], dtype=float)
    except (GroundingError, OSError, KeyError, ValueError) as exc:
        return target, [f"the deployment {label} was not checked against the skill's: {exc}"]
    source = Target.from_model(skill.geometry, skill.source.target)
    assert source.direction is not None
    points = points_obj @ poses[0, :3, :3].T + poses[0, :3, 3]
    checked = check_deployment_axis(
        target.direction,
        reg.T_dep_src[:3, :3] @ source.direction,
        poses,
        points,
        tol_pos_m=phase_tolerances(skill.phases, OptimizerSettings())[0],
        label=label,
    )
    if not checked.corrected:
        return target, []
    assert checked.warning is not None
    return replace(target, direction=checked.direction), [checked.warning]


def _hinged_body_registration(
    src_scene: Any, src_reply: SourceReply, scene: Any, reply: DeployReply
) -> Any:
    """The source -> deployment registration of the hinged body: the target's box
    segmented in both scenes (used when no registration of the manipulated part is at
    hand). Raises GroundingError when segmentation or registration fails."""
    from strep.grounding.register import register_masks
    from strep.grounding.segment import segment_object

    src_cue, dep_cue = src_reply.grounding.target, reply.grounding.target
    src_mask = segment_object(src_scene, src_cue.box, point=src_cue.point, cue="target.box")
    dep_mask = segment_object(scene, dep_cue.box, point=dep_cue.point, cue="target.box")
    return register_masks(src_scene, src_mask, scene, dep_mask, label=dep_cue.label)


def summary(result: AdaptResult) -> dict[str, Any]:
    """A short, printable account of an adaptation."""
    b = result.binding
    feasible = sum(1 for c in b.grasp_candidates if c.feasible)
    policies = ", ".join(
        f"{p.name}: {p.orientation.mode.value}" for p in b.phases if p.orientation is not None
    )
    return {
        "binding": str(result.path),
        "skill": f"{b.skill.name} {b.skill.version}",
        "objects": f"{b.grounding.manipulated.label} -> {b.grounding.target.label}",
        "object frame": result.object_frame,
        "orientation": policies,
        "grasp candidates": f"{feasible} feasible of {len(b.grasp_candidates)}",
        "vlm": f"{b.provenance.vlm} ({result.deploy_origin})",
        **(
            {"grounding checks": "; ".join(b.provenance.grounding)}
            if b.provenance.grounding
            else {}
        ),
    }
