"""What the acquire and adapt stages share about the VLM: options, instructions, requests.

A stage builds the prompt, attaches the scene image (and keyframes), asks its client
through the validated-reply loop and, in record mode, saves the validated reply into the
scene's ``vlm/`` folder for replay.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from strep.errors import StrepInputError
from strep.scene import Scene, SceneError, load_scene
from strep.vlm.clients import Message, VLMClient, make_client, save_reply
from strep.vlm.keyframes import png_bytes
from strep.vlm.prompts import RenderedPrompt
from strep.vlm.validation import DEFAULT_RETRIES, ReplyContext, ValidatedReply, obtain_reply


@dataclass(frozen=True)
class VLMOptions:
    """How a stage gets its replies: ``backend`` recorded | live, ``record`` live replies into
    the scene's ``vlm/``, bounded ``retries`` after an invalid live reply, live-server flags."""

    backend: str = "recorded"
    record: bool = False
    retries: int = DEFAULT_RETRIES
    base_url: str | None = None
    model: str | None = None
    api_key: str | None = field(default=None, repr=False)  # never printed nor recorded
    timeout: float | None = None

    def client(self, scene_dir: Path) -> VLMClient:
        if self.record and self.backend != "live":
            raise StrepInputError("--record saves live replies: use it with --vlm live")
        return make_client(
            self.backend,
            scene_dir,
            base_url=self.base_url,
            model=self.model,
            api_key=self.api_key,
            timeout=self.timeout,
        )


def load_scene_input(path: Path, *, role: str) -> Scene:
    """Load a scene directory; a broken one is bad input naming the file (exit 2)."""
    try:
        return load_scene(path)
    except SceneError as exc:
        raise StrepInputError(f"{role} scene: {exc}") from None


def resolve_instruction(flag: str | None, scene: Scene, *, fallback: str | None = None) -> str:
    """The -i flag wins over the scene's instruction.txt, which wins over ``fallback``."""
    for text in (flag, scene.instruction, fallback):
        if text is not None and text.strip():
            return text.strip()
    raise StrepInputError(
        f"{scene.path}: no instruction: pass -i TEXT or write {scene.path / 'instruction.txt'}"
    )


def now_iso() -> str:
    """The current UTC time, ISO 8601, seconds resolution."""
    return datetime.now(UTC).replace(microsecond=0).isoformat().replace("+00:00", "Z")


def ask(
    client: VLMClient,
    prompt: RenderedPrompt,
    images: list[bytes],
    ctx: ReplyContext,
    *,
    options: VLMOptions,
    scene_dir: Path,
) -> ValidatedReply:
    """One validated reply for ``prompt`` with ``images`` (PNG bytes), recorded if asked."""
    messages = [Message("user", prompt.text, images=tuple(images))]
    reply = obtain_reply(client, prompt.kind, messages, ctx, max_retries=options.retries)
    if options.record and client.live:
        save_reply(scene_dir, prompt.kind, reply.data)
    return reply


def scene_png(scene: Scene) -> bytes:
    """The scene's rgb.png as the VLM sees it (its own file bytes when readable)."""
    path = scene.path / "rgb.png"
    try:
        return path.read_bytes()
    except OSError:
        return png_bytes(scene.rgb)
