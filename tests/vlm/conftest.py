"""Fixtures of the VLM tests: a scripted chat-completions server on 127.0.0.1, sample
replies, and synthetic-world cases with the skills acquired from them.

Rendering a world case takes seconds, so generated cases are cached across runs under
``$STREP_TEST_CACHE`` (default ``~/.cache/strep-tests``), keyed by a hash of the world's
source code: a change to ``strep/world`` regenerates them.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest


@dataclass
class Scripted:
    """One scripted HTTP answer: status, body (dict -> JSON), headers, delay [s] before it."""

    status: int = 200
    body: Any = None
    headers: dict[str, str] = field(default_factory=dict)
    delay: float = 0.0


def chat(content: Any) -> Scripted:
    """A 200 chat-completions answer whose message content is ``content`` (dict -> JSON text)."""
    text = content if isinstance(content, str) else json.dumps(content)
    return Scripted(
        body={
            "id": "x",
            "object": "chat.completion",
            "choices": [{"index": 0, "message": {"role": "assistant", "content": text}}],
        }
    )


class FakeVLMServer:
    """A real HTTP server in a thread; answers POST /v1/chat/completions from a script.

    When the script runs out the last answer repeats. ``requests`` holds every parsed body
    and ``headers`` every request's headers.
    """

    def __init__(self) -> None:
        self.script: list[Scripted] = []
        self.requests: list[dict[str, Any]] = []
        self.headers: list[dict[str, str]] = []
        self.paths: list[str] = []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: Any) -> None:
                pass

            def do_POST(self) -> None:
                length = int(self.headers.get("Content-Length", "0"))
                raw = self.rfile.read(length)
                outer.paths.append(self.path)
                outer.headers.append(dict(self.headers.items()))
                outer.requests.append(json.loads(raw))
                index = min(len(outer.requests) - 1, len(outer.script) - 1)
                answer = outer.script[index]
                if answer.delay:
                    time.sleep(answer.delay)
                body = answer.body
                data = body.encode() if isinstance(body, str) else json.dumps(body).encode()
                try:
                    self.send_response(answer.status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    for k, v in answer.headers.items():
                        self.send_header(k, v)
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    @property
    def base_url(self) -> str:
        host, port = self.httpd.server_address[:2]
        return f"http://{host}:{port}/v1"

    def __enter__(self) -> FakeVLMServer:
        self.thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        self.thread.join(timeout=5)


@pytest.fixture
def vlm_server() -> Iterator[FakeVLMServer]:
    with FakeVLMServer() as server:
        yield server


#: Image size (width, height) and video length the sample replies are written for.
IMAGE_SIZE = (64, 48)
FRAME_COUNT = 50


def source_reply() -> dict[str, Any]:
    """A valid source reply for a 64x48 image and a 50-frame video (point_normal)."""
    return {
        "geometry": "point_normal",
        "phases": [
            {"name": "approach", "frames": [0, 19], "motion": "transition"},
            {
                "name": "place",
                "frames": [20, 49],
                "motion": "retain_video",
                "reference": "target",
                "orientation": {
                    "mode": "axis_constrained",
                    "axis": {
                        "object_axis": [0, 0, 1],
                        "reference": "target",
                        "relation": "aligned",
                    },
                    "residual": "free",
                },
            },
        ],
        "grounding": {
            "manipulated": {"label": "bottle", "point": [10, 20], "box": [5, 10, 15, 30]},
            "target": {
                "label": "plate",
                "box": [30, 20, 60, 40],
                "surface": [[35, 25], [55, 25], [45, 35]],
            },
        },
        "rationale": "Carry the bottle, then place it upright.",
    }


def deploy_reply() -> dict[str, Any]:
    """A valid deployment reply for the skill of :func:`source_reply`."""
    return {
        "geometry": "point_normal",
        "phases": [
            {"name": "approach"},
            {"name": "place", "orientation": {"mode": "free"}},
        ],
        "grounding": {
            "manipulated": {"label": "bottle", "point": [40, 20], "box": [35, 10, 45, 30]},
            "target": {
                "label": "plate",
                "box": [2, 20, 28, 40],
                "surface": [[5, 25], [25, 25], [15, 35]],
            },
        },
    }


def grasp_reply() -> dict[str, Any]:
    return {
        "proposals": [
            {"anchor": [40, 15], "pointing": "down", "opening": {"cue": "normal"}},
            {
                "anchor": [40, 20],
                "pointing": "inward",
                "opening": {"cue": "pixels", "pixels": [[36, 20], [44, 20]]},
            },
            {
                "anchor": [40, 25],
                "pointing": "down",
                "opening": {"cue": "pixels", "pixels": [[36, 25], [44, 25]]},
            },
        ]
    }


@pytest.fixture
def vlm() -> SimpleNamespace:
    """The helpers above, for test modules (importlib mode cannot import conftest)."""
    return SimpleNamespace(
        Scripted=Scripted,
        chat=chat,
        IMAGE_SIZE=IMAGE_SIZE,
        FRAME_COUNT=FRAME_COUNT,
        source_reply=source_reply,
        deploy_reply=deploy_reply,
        grasp_reply=grasp_reply,
    )


# --------------------------------------------------------------------------- world cases

WORLD_SRC = Path(__file__).resolve().parents[2] / "strep" / "world"


def _world_hash() -> str:
    h = hashlib.sha256()
    for path in sorted(WORLD_SRC.rglob("*.py")):
        h.update(path.relative_to(WORLD_SRC).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _cache_root() -> Path:
    base = os.environ.get("STREP_TEST_CACHE")
    return Path(base) if base else Path.home() / ".cache" / "strep-tests"


@pytest.fixture(scope="session")
def world_case():
    """case(task, reuse=None) -> a directory holding source/, deploy/ and truth.json."""
    root = _cache_root() / f"world-{_world_hash()}"
    for stale in root.parent.glob("world-*"):  # cases of older world code
        if stale != root:
            shutil.rmtree(stale, ignore_errors=True)

    def get(task: str, reuse: str | None = None) -> Path:
        key = f"{task}-{reuse or 'plain'}"
        path = root / key
        if not (path / "truth.json").is_file():
            root.mkdir(parents=True, exist_ok=True)
            tmp = root / f".{key}.{os.getpid()}.tmp"
            shutil.rmtree(tmp, ignore_errors=True)
            from strep.world import generate_case

            generate_case(task, tmp, reuse=reuse)
            shutil.rmtree(path, ignore_errors=True)
            os.replace(tmp, path)
        return path

    return get


@pytest.fixture(scope="session")
def skills(world_case, tmp_path_factory):
    """task -> a skill acquired (once per session) from the task's source scene."""
    made: dict[str, Path] = {}
    base = tmp_path_factory.mktemp("skills")

    def get(task: str) -> Path:
        if task not in made:
            case = world_case(task)
            made[task] = base / task
            from strep.stages.acquire import acquire

            acquire(case / "source", made[task])
        return made[task]

    return get
