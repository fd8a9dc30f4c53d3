"""The live VLM client's API key never reaches a repr, a message, a log or a written file."""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import pytest
from reliability_support import Good, run_cli

SECRET = "sk-test-SECRET-0123456789abcdef"


def test_client_and_options_repr_hide_the_key() -> None:
    from strep.vlm.clients import OpenAIClient
    from strep.vlm.session import VLMOptions

    client = OpenAIClient(model="m", base_url="http://127.0.0.1:9/v1", api_key=SECRET)
    options = VLMOptions(backend="live", api_key=SECRET)
    for text in (repr(client), str(client), repr(options), str(options)):
        assert SECRET not in text
    assert client.api_key == SECRET  # still used for the request


class _Server:
    """Answers every chat request with ``reply`` (or HTTP ``status``); records headers."""

    def __init__(self, reply: str, status: int = 200) -> None:
        self.auth: list[str] = []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: Any) -> None:
                pass

            def do_POST(self) -> None:
                self.rfile.read(int(self.headers.get("Content-Length", "0")))
                outer.auth.append(self.headers.get("Authorization", ""))
                body = {"choices": [{"message": {"role": "assistant", "content": reply}}]}
                if status != 200:
                    body = {"error": {"message": "bad key"}}
                data = json.dumps(body).encode()
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"


@pytest.fixture
def server(good: Good) -> Iterator[_Server]:
    s = _Server((good.source / "vlm" / "source.json").read_text(encoding="utf-8"))
    yield s
    s.httpd.shutdown()
    s.httpd.server_close()


def _files_holding(root: Path, needle: str) -> list[Path]:
    return [p for p in root.rglob("*") if p.is_file() and needle.encode() in p.read_bytes()]


def test_live_acquire_and_compile_never_write_or_print_the_key(
    good: Good, server: _Server, tmp_path: Path
) -> None:
    skill = tmp_path / "skill"
    live = ["--vlm", "live", "--vlm-url", server.url, "--vlm-model", "m", "--vlm-key", SECRET]
    rc, out, err = run_cli("acquire", good.source, "-o", skill, *live, "--record")
    assert rc == 0, out + err
    assert server.auth and all(a == f"Bearer {SECRET}" for a in server.auth)
    assert SECRET not in out + err
    assert _files_holding(skill, SECRET) == [] and _files_holding(good.source, SECRET) == []
    rc, out, err = run_cli("compile", skill, good.deploy, "-o", tmp_path / "o", "-q", "--no-plots")
    assert SECRET not in out + err
    assert _files_holding(tmp_path / "o", SECRET) == []


def test_a_refused_key_is_not_echoed(good: Good, tmp_path: Path) -> None:
    s = _Server("", status=401)
    try:
        rc, out, err = run_cli(
            "acquire", good.source, "-o", tmp_path / "sk", "--vlm", "live",
            "--vlm-url", s.url, "--vlm-model", "m", "--vlm-key", SECRET,
        )  # fmt: skip
    finally:
        s.httpd.shutdown()
        s.httpd.server_close()
    assert rc == 2, out + err
    assert "401" in err and SECRET not in out + err
