"""VLM clients behind one protocol: a live OpenAI-compatible server, or recorded replies.

:class:`OpenAIClient` speaks the chat-completions API with the standard library only
(``urllib``): images go as PNG data URLs, the reply is requested as a JSON object, every
request has a timeout, and 429 / 5xx / transport failures are retried a bounded number
of times with exponential backoff (honouring ``Retry-After``). The same client serves
OpenAI, vLLM (``http://host:8000/v1``) and Ollama (``http://localhost:11434/v1``).
:class:`RecordedClient` replays ``vlm/<kind>.json`` from a scene directory. Validation
of what either returns lives in :mod:`strep.vlm.validation`.

Configuration (flags win): ``STREP_VLM_BASE_URL`` (default ``https://api.openai.com/v1``),
``STREP_VLM_MODEL``, ``STREP_VLM_API_KEY`` or ``OPENAI_API_KEY`` (optional for local
servers), ``STREP_VLM_TIMEOUT`` seconds. A server that rejects ``response_format`` (HTTP
400 naming it) is asked again without it.
"""

from __future__ import annotations

import email.utils
import http.client
import json
import os
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal, Protocol, runtime_checkable

from strep.fileio import write_text_output
from strep.vlm.errors import ReplyMissing, VLMError, VLMUnavailable
from strep.vlm.keyframes import data_url

DEFAULT_BASE_URL = "https://api.openai.com/v1"
RETRY_STATUS = frozenset({408, 409, 425, 429, 500, 502, 503, 504})


@dataclass(frozen=True)
class Message:
    """One chat message: text plus PNG images (sent after the text)."""

    role: Literal["system", "user", "assistant"]
    text: str
    images: tuple[bytes, ...] = ()


@dataclass(frozen=True)
class Reply:
    """The raw text of one reply and where it came from (URL or file path)."""

    text: str
    origin: str


@runtime_checkable
class VLMClient(Protocol):
    """Anything that answers a prompt of kind ``source``, ``deploy`` or ``grasps``."""

    @property
    def model(self) -> str:
        """Name recorded in provenance: the model, or ``recorded``."""
        ...

    @property
    def live(self) -> bool:
        """True if asking again can give a different reply (so retries make sense)."""
        ...

    def complete(self, kind: str, messages: Sequence[Message]) -> Reply:
        """The reply to ``messages`` (a conversation ending with a user message)."""
        ...


# --------------------------------------------------------------------------- recorded


#: A recorded reply file above this size is refused before it is read.
MAX_RECORDED_BYTES = 2_000_000


@dataclass(frozen=True)
class RecordedClient:
    """Replays ``<scene_dir>/vlm/<kind>.json``; fails naming the file when it is missing."""

    scene_dir: Path
    model: str = "recorded"
    live: bool = False

    def path(self, kind: str) -> Path:
        return Path(self.scene_dir) / "vlm" / f"{kind}.json"

    def has(self, kind: str) -> bool:
        return self.path(kind).is_file()

    def complete(self, kind: str, messages: Sequence[Message]) -> Reply:
        path = self.path(kind)
        if not path.is_file():
            raise ReplyMissing(
                f"{path}: no recorded {kind} reply; record one (--vlm live --record) or ask a "
                "live VLM (--vlm live)"
            )
        try:
            if path.stat().st_size > MAX_RECORDED_BYTES:
                raise ReplyMissing(
                    f"{path}: recorded reply is larger than {MAX_RECORDED_BYTES // 1_000_000} MB"
                )
            return Reply(path.read_text(encoding="utf-8"), str(path))
        except UnicodeDecodeError as exc:
            raise ReplyMissing(f"{path}: recorded reply is not UTF-8 text ({exc.reason})") from None
        except OSError as exc:
            raise ReplyMissing(f"{path}: cannot read recorded reply: {exc}") from None


def save_reply(scene_dir: str | Path, kind: str, data: Any) -> Path:
    """Write a validated reply to ``<scene_dir>/vlm/<kind>.json`` atomically (for replay)."""
    path = Path(scene_dir) / "vlm" / f"{kind}.json"
    write_text_output(path, json.dumps(data, indent=2, ensure_ascii=False) + "\n", what="reply")
    return path


# --------------------------------------------------------------------------- live


def _retry_after(value: str | None) -> float | None:
    """Seconds from a Retry-After header (delta-seconds or HTTP date), None if absent."""
    if value is None:
        return None
    value = value.strip()
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    return max(0.0, (when - datetime.now(UTC)).total_seconds())


def _content_text(content: Any) -> str | None:
    if isinstance(content, str):
        return content
    if isinstance(content, list):  # some servers return content parts
        texts = [p.get("text") for p in content if isinstance(p, dict)]
        joined = "".join(t for t in texts if isinstance(t, str))
        return joined or None
    return None


@dataclass
class OpenAIClient:
    """A chat-completions client (OpenAI, vLLM, Ollama, ...) using only urllib.

    ``timeout`` [s] per request; up to ``max_retries`` retries on 429 / 5xx / timeouts /
    connection errors, waiting ``backoff * 2**attempt`` s (capped at ``max_backoff``) or
    the server's ``Retry-After``.
    """

    model: str
    base_url: str = DEFAULT_BASE_URL
    api_key: str | None = field(default=None, repr=False)  # never printed nor recorded
    timeout: float = 120.0
    max_retries: int = 4
    backoff: float = 1.0
    max_backoff: float = 60.0
    json_mode: bool = True
    temperature: float | None = 0.0
    max_tokens: int | None = None
    sleep: Callable[[float], None] = field(default=time.sleep, repr=False)
    live: bool = True

    def __post_init__(self) -> None:
        if not self.base_url.startswith(("http://", "https://")):
            raise VLMError(
                f"VLM base URL {self.base_url!r} must start with http:// or https:// "
                "(e.g. http://localhost:8000/v1)"
            )

    @classmethod
    def from_env(
        cls,
        *,
        base_url: str | None = None,
        model: str | None = None,
        api_key: str | None = None,
        timeout: float | None = None,
        **options: Any,
    ) -> OpenAIClient:
        """Build from flags, falling back to the ``STREP_VLM_*`` environment variables."""
        base = base_url or os.environ.get("STREP_VLM_BASE_URL") or DEFAULT_BASE_URL
        name = model or os.environ.get("STREP_VLM_MODEL")
        if not name:
            raise VLMError(
                "no VLM model given: pass --vlm-model or set STREP_VLM_MODEL "
                "(and STREP_VLM_BASE_URL for a local vLLM/Ollama server)"
            )
        key = api_key or os.environ.get("STREP_VLM_API_KEY") or os.environ.get("OPENAI_API_KEY")
        if timeout is None and os.environ.get("STREP_VLM_TIMEOUT"):
            try:
                timeout = float(os.environ["STREP_VLM_TIMEOUT"])
            except ValueError:
                raise VLMError("STREP_VLM_TIMEOUT must be a number of seconds") from None
        if timeout is not None:
            options["timeout"] = timeout
        return cls(model=name, base_url=base, api_key=key or None, **options)

    @property
    def url(self) -> str:
        return self.base_url.rstrip("/") + "/chat/completions"

    def payload(self, messages: Sequence[Message]) -> dict[str, Any]:
        """The request body: images as data URLs after each message's text."""
        out: list[dict[str, Any]] = []
        for m in messages:
            if m.images:
                parts: list[dict[str, Any]] = [{"type": "text", "text": m.text}]
                parts += [
                    {"type": "image_url", "image_url": {"url": data_url(png)}} for png in m.images
                ]
                out.append({"role": m.role, "content": parts})
            else:
                out.append({"role": m.role, "content": m.text})
        body: dict[str, Any] = {"model": self.model, "messages": out}
        if self.json_mode:
            body["response_format"] = {"type": "json_object"}
        if self.temperature is not None:
            body["temperature"] = self.temperature
        if self.max_tokens is not None:
            body["max_tokens"] = self.max_tokens
        return body

    def complete(self, kind: str, messages: Sequence[Message]) -> Reply:
        data = json.dumps(self.payload(messages)).encode("utf-8")
        headers = {"Content-Type": "application/json", "Accept": "application/json"}
        if self.api_key:
            headers["Authorization"] = f"Bearer {self.api_key}"
        attempts = self.max_retries + 1
        last = ""
        for attempt in range(attempts):
            request = urllib.request.Request(self.url, data=data, headers=headers, method="POST")
            wait: float | None = None
            try:
                with urllib.request.urlopen(request, timeout=self.timeout) as response:
                    body = response.read()
                return Reply(self._parse(body), self.url)
            except urllib.error.HTTPError as exc:
                detail = _error_detail(exc)
                last = f"HTTP {exc.code} {exc.reason}{detail}"
                if exc.code == 400 and self.json_mode and "response_format" in detail:
                    # a server without JSON mode (some vLLM/Ollama builds): ask without it;
                    # the validation loop parses and checks the reply either way
                    return replace(self, json_mode=False).complete(kind, messages)
                if exc.code not in RETRY_STATUS:
                    raise VLMError(f"{self.url}: {kind} request failed: {last}") from None
                wait = _retry_after(exc.headers.get("Retry-After") if exc.headers else None)
            except TimeoutError:
                last = f"no reply within {self.timeout:g} s"
            except urllib.error.URLError as exc:
                if isinstance(exc.reason, TimeoutError):
                    last = f"no reply within {self.timeout:g} s"
                else:
                    last = f"cannot connect: {exc.reason}"
            except (ConnectionError, http.client.HTTPException) as exc:
                last = f"connection failed: {type(exc).__name__}: {exc}"
            if attempt + 1 < attempts:
                delay = self.backoff * 2**attempt if wait is None else wait
                self.sleep(min(delay, self.max_backoff))
        raise VLMUnavailable(
            f"{self.url}: {kind} request failed after {attempts} attempts; last: {last}"
        )

    def _parse(self, body: bytes) -> str:
        try:
            envelope = json.loads(body)
            message = envelope["choices"][0]["message"]
        except (ValueError, KeyError, IndexError, TypeError):
            excerpt = body[:200].decode("utf-8", "replace")
            raise VLMError(f"{self.url}: not a chat-completions response: {excerpt!r}") from None
        text = _content_text(message.get("content") if isinstance(message, dict) else None)
        if text is None:
            raise VLMError(f"{self.url}: the response holds no message content")
        return text


def _error_detail(exc: urllib.error.HTTPError) -> str:
    try:
        raw = exc.read()[:500].decode("utf-8", "replace")
    except Exception:
        return ""
    try:
        err = json.loads(raw).get("error")
        msg = err.get("message") if isinstance(err, dict) else err
        if isinstance(msg, str) and msg:
            return f": {msg}"
    except (ValueError, AttributeError):
        pass
    return f": {raw.strip()}" if raw.strip() else ""


def make_client(
    backend: str,
    scene_dir: Path,
    *,
    base_url: str | None = None,
    model: str | None = None,
    api_key: str | None = None,
    timeout: float | None = None,
) -> VLMClient:
    """``recorded`` -> :class:`RecordedClient` of ``scene_dir``; ``live`` -> from flags/env."""
    if backend == "recorded":
        return RecordedClient(Path(scene_dir))
    if backend == "live":
        return OpenAIClient.from_env(
            base_url=base_url, model=model, api_key=api_key, timeout=timeout
        )
    raise VLMError(f"unknown VLM backend {backend!r}; expected 'recorded' or 'live'")
