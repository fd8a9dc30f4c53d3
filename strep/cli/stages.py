"""``strep acquire`` and ``strep adapt``: stages 1 and 2 from the command line (SPEC 8).

Thin layers over :mod:`strep.stages.acquire` and :mod:`strep.stages.adapt`. Replies come
from the scene's recorded ``vlm/*.json`` (``--vlm recorded``, the default) or a live
OpenAI-compatible server (``--vlm live``; ``--record`` saves its validated replies into
the scene for replay). Heavy modules are imported inside the command bodies.
"""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

if TYPE_CHECKING:
    from strep.vlm.session import VLMOptions


class Backend(StrEnum):
    recorded = "recorded"
    live = "live"


def register(app: typer.Typer) -> None:
    """Add acquire and adapt to ``app``."""
    app.command("acquire")(acquire)
    app.command("adapt")(adapt)


InstructionOpt = Annotated[
    str | None,
    typer.Option("--instruction", "-i", help="Task instruction (wins over instruction.txt)."),
]
BackendOpt = Annotated[
    Backend,
    typer.Option(
        "--vlm", help="recorded: the scene's vlm/*.json; live: an OpenAI-compatible server."
    ),
]
RecordOpt = Annotated[
    bool, typer.Option("--record", help="Save validated live replies into the scene's vlm/.")
]
UrlOpt = Annotated[
    str | None,
    typer.Option("--vlm-url", help="Base URL of the server (env STREP_VLM_BASE_URL)."),
]
ModelOpt = Annotated[
    str | None, typer.Option("--vlm-model", help="Model name (env STREP_VLM_MODEL).")
]
KeyOpt = Annotated[
    str | None,
    typer.Option(
        "--vlm-key",
        help="API key (env STREP_VLM_API_KEY or OPENAI_API_KEY; prefer the environment).",
    ),
]
TimeoutOpt = Annotated[
    float | None,
    typer.Option("--vlm-timeout", help="Seconds per request (env STREP_VLM_TIMEOUT)."),
]
RetriesOpt = Annotated[
    int,
    typer.Option("--retries", min=0, max=10, help="Re-asks after an invalid live reply."),
]


def _options(
    backend: Backend,
    record: bool,
    retries: int,
    url: str | None,
    model: str | None,
    key: str | None,
    timeout: float | None,
) -> VLMOptions:
    from strep.vlm.session import VLMOptions

    return VLMOptions(
        backend=backend.value,
        record=record,
        retries=retries,
        base_url=url,
        model=model,
        api_key=key,
        timeout=timeout,
    )


def _print(summary: dict[str, Any]) -> None:
    width = max(len(k) for k in summary)
    for key, value in summary.items():
        typer.echo(f"{key + ':':<{width + 2}}{value}")


def acquire(
    source_scene: Annotated[
        Path, typer.Argument(help="Source scene directory (rgb, depth, camera, flow.npz).")
    ],
    output: Annotated[Path, typer.Option("--output", "-o", help="Skill directory to create.")],
    instruction: InstructionOpt = None,
    backend: BackendOpt = Backend.recorded,
    record: RecordOpt = False,
    force: Annotated[
        bool, typer.Option("--force", help="Replace an existing skill directory.")
    ] = False,
    name: Annotated[
        str | None, typer.Option("--name", help="Skill name (default: the directory name).")
    ] = None,
    keyframes: Annotated[
        int, typer.Option("--keyframes", min=0, max=32, help="Video keyframes shown to the VLM.")
    ] = 8,
    contact_sheet: Annotated[
        bool,
        typer.Option(
            "--contact-sheet", help="Send the keyframes tiled into one image (few-image servers)."
        ),
    ] = False,
    retries: RetriesOpt = 2,
    vlm_url: UrlOpt = None,
    vlm_model: ModelOpt = None,
    vlm_key: KeyOpt = None,
    vlm_timeout: TimeoutOpt = None,
) -> None:
    """Stage 1: acquire a skill from a source scene and its video."""
    from strep.stages.acquire import acquire as run
    from strep.stages.acquire import summary

    options = _options(backend, record, retries, vlm_url, vlm_model, vlm_key, vlm_timeout)
    result = run(
        source_scene,
        output,
        instruction=instruction,
        vlm=options,
        name=name,
        force=force,
        keyframes=keyframes,
        contact=contact_sheet,
    )
    _print(summary(result))
    for warning in result.warnings:  # the motion recovery's self-diagnosis
        typer.echo(f"warning: {warning}", err=True)


def adapt(
    skill_dir: Annotated[Path, typer.Argument(help="Skill directory (skill.yaml).")],
    deploy_scene: Annotated[Path, typer.Argument(help="Deployment scene directory.")],
    instruction: InstructionOpt = None,
    backend: BackendOpt = Backend.recorded,
    record: RecordOpt = False,
    retries: RetriesOpt = 2,
    vlm_url: UrlOpt = None,
    vlm_model: ModelOpt = None,
    vlm_key: KeyOpt = None,
    vlm_timeout: TimeoutOpt = None,
) -> None:
    """Stage 2: adapt a skill to a deployment scene; writes DEPLOY_SCENE/deployment.yaml."""
    from strep.stages.adapt import adapt as run
    from strep.stages.adapt import summary

    options = _options(backend, record, retries, vlm_url, vlm_model, vlm_key, vlm_timeout)
    result = run(skill_dir, deploy_scene, instruction=instruction, vlm=options)
    _print(summary(result))
