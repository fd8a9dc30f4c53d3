"""The OpenAI-compatible client and the validation loop against a real HTTP server."""

from __future__ import annotations

import json
import time

import pytest

from strep.errors import StrepInputError
from strep.vlm.clients import Message, OpenAIClient, RecordedClient, _retry_after, save_reply
from strep.vlm.errors import ReplyInvalid, ReplyMissing, VLMError, VLMUnavailable
from strep.vlm.validation import ReplyContext, obtain_reply


def client_for(server, *, sleeps=None, **options) -> OpenAIClient:
    recorder = sleeps.append if sleeps is not None else (lambda s: None)
    return OpenAIClient(
        model="test-model",
        base_url=server.base_url,
        api_key="sk-test",
        backoff=0.5,
        sleep=recorder,
        **options,
    )


def ctx(vlm) -> ReplyContext:
    return ReplyContext(image_size=vlm.IMAGE_SIZE, frame_count=vlm.FRAME_COUNT)


PROMPT = [Message("user", "the prompt", images=(b"\x89PNG fake",))]


def test_good_reply_in_one_request(vlm_server, vlm) -> None:
    vlm_server.script = [vlm.chat(vlm.source_reply())]
    got = obtain_reply(client_for(vlm_server), "source", PROMPT, ctx(vlm))
    assert got.attempts == 1
    assert got.model.geometry == "point_normal"
    assert got.data == vlm.source_reply()
    (body,) = vlm_server.requests
    assert vlm_server.paths == ["/v1/chat/completions"]
    assert body["model"] == "test-model"
    assert body["response_format"] == {"type": "json_object"}
    parts = body["messages"][0]["content"]
    assert parts[0] == {"type": "text", "text": "the prompt"}
    assert parts[1]["image_url"]["url"].startswith("data:image/png;base64,")
    assert vlm_server.headers[0]["Authorization"] == "Bearer sk-test"


def test_fenced_json_is_accepted(vlm_server, vlm) -> None:
    vlm_server.script = [vlm.chat("```json\n" + json.dumps(vlm.source_reply()) + "\n```")]
    assert obtain_reply(client_for(vlm_server), "source", PROMPT, ctx(vlm)).attempts == 1


def test_malformed_json_is_sent_back_then_fixed(vlm_server, vlm) -> None:
    vlm_server.script = [vlm.chat('{"geometry": "point_normal", '), vlm.chat(vlm.source_reply())]
    got = obtain_reply(client_for(vlm_server), "source", PROMPT, ctx(vlm))
    assert got.attempts == 2
    second = vlm_server.requests[1]["messages"]
    assert [m["role"] for m in second] == ["user", "assistant", "user"]
    assert second[1]["content"] == '{"geometry": "point_normal", '
    assert "not valid JSON" in second[2]["content"]


def test_malformed_json_forever_fails_after_bounded_retries(vlm_server, vlm) -> None:
    vlm_server.script = [vlm.chat("I think the bottle goes on the plate.")]
    with pytest.raises(ReplyInvalid, match="after 3 attempts") as info:
        obtain_reply(client_for(vlm_server), "source", PROMPT, ctx(vlm), max_retries=2)
    assert len(vlm_server.requests) == 3
    assert isinstance(info.value, StrepInputError)
    assert "not valid JSON" in str(info.value)


def test_schema_invalid_reply_retries_with_its_errors(vlm_server, vlm) -> None:
    bad = vlm.source_reply()
    bad["geometry"] = "cylinder"
    bad["grounding"]["manipulated"]["point"] = [999, 20]  # also outside the 64x48 image
    vlm_server.script = [vlm.chat(bad), vlm.chat(vlm.source_reply())]
    got = obtain_reply(client_for(vlm_server), "source", PROMPT, ctx(vlm))
    assert got.attempts == 2
    feedback = vlm_server.requests[1]["messages"][-1]["content"]
    assert "geometry" in feedback and "cylinder" in feedback
    assert json.loads(vlm_server.requests[1]["messages"][1]["content"]) == bad


def test_semantic_errors_are_sent_back(vlm_server, vlm) -> None:
    bad = vlm.source_reply()
    bad["grounding"]["manipulated"]["point"] = [999, 20]
    bad["phases"][1]["frames"] = [20, 80]
    vlm_server.script = [vlm.chat(bad), vlm.chat(vlm.source_reply())]
    got = obtain_reply(client_for(vlm_server), "source", PROMPT, ctx(vlm))
    assert got.attempts == 2
    feedback = vlm_server.requests[1]["messages"][-1]["content"]
    assert "grounding.manipulated.point: pixel [999, 20] is outside the 64x48 image" in feedback
    assert "beyond the video's last frame 49" in feedback


def test_timeout_is_retried_then_fails_clearly(vlm_server, vlm) -> None:
    vlm_server.script = [vlm.Scripted(delay=1.0, body=vlm.chat(vlm.source_reply()).body)]
    sleeps: list[float] = []
    client = client_for(vlm_server, sleeps=sleeps, timeout=0.2, max_retries=1)
    t0 = time.monotonic()
    with pytest.raises(VLMUnavailable, match=r"after 2 attempts; last: no reply within 0.2 s"):
        client.complete("source", PROMPT)
    assert time.monotonic() - t0 < 1.5  # two 0.2 s timeouts, not two 1 s replies
    assert sleeps == [0.5]


def test_timeout_then_success(vlm_server, vlm) -> None:
    good = vlm.chat(vlm.source_reply())
    vlm_server.script = [vlm.Scripted(delay=1.0, body=good.body), good]
    client = client_for(vlm_server, timeout=0.3, max_retries=2)
    assert json.loads(client.complete("source", PROMPT).text) == vlm.source_reply()


def test_429_then_success_honours_retry_after(vlm_server, vlm) -> None:
    vlm_server.script = [
        vlm.Scripted(
            status=429, body={"error": {"message": "slow down"}}, headers={"Retry-After": "3"}
        ),
        vlm.chat(vlm.source_reply()),
    ]
    sleeps: list[float] = []
    got = obtain_reply(client_for(vlm_server, sleeps=sleeps), "source", PROMPT, ctx(vlm))
    assert got.attempts == 1  # transport retries are not validation attempts
    assert len(vlm_server.requests) == 2
    assert sleeps == [3.0]


def test_500_forever_is_bounded_with_exponential_backoff(vlm_server, vlm) -> None:
    vlm_server.script = [vlm.Scripted(status=500, body={"error": {"message": "boom"}})]
    sleeps: list[float] = []
    client = client_for(vlm_server, sleeps=sleeps, max_retries=3, max_backoff=1.5)
    with pytest.raises(VLMUnavailable) as info:
        obtain_reply(client, "source", PROMPT, ctx(vlm))
    assert len(vlm_server.requests) == 4
    assert sleeps == [0.5, 1.0, 1.5]  # 0.5 * 2**k, capped at max_backoff
    assert "after 4 attempts" in str(info.value) and "HTTP 500" in str(info.value)
    assert "boom" in str(info.value)
    assert info.value.exit_code == 2


def test_client_error_is_not_retried(vlm_server, vlm) -> None:
    vlm_server.script = [vlm.Scripted(status=401, body={"error": {"message": "bad key"}})]
    with pytest.raises(VLMError, match=r"HTTP 401.*bad key"):
        client_for(vlm_server).complete("source", PROMPT)
    assert len(vlm_server.requests) == 1


def test_server_without_json_mode_is_asked_without_it(vlm_server, vlm) -> None:
    vlm_server.script = [
        vlm.Scripted(status=400, body={"error": {"message": "response_format is not supported"}}),
        vlm.chat(vlm.source_reply()),
    ]
    got = obtain_reply(client_for(vlm_server), "source", PROMPT, ctx(vlm))
    assert got.attempts == 1
    first, second = vlm_server.requests
    assert "response_format" in first and "response_format" not in second


def test_non_chat_response_is_a_clear_error(vlm_server, vlm) -> None:
    vlm_server.script = [vlm.Scripted(body="<html>proxy</html>")]
    with pytest.raises(VLMError, match="not a chat-completions response"):
        client_for(vlm_server).complete("source", PROMPT)


def test_connection_refused_is_bounded(vlm) -> None:
    client = OpenAIClient(
        model="m", base_url="http://127.0.0.1:9/v1", max_retries=1, sleep=lambda s: None
    )
    with pytest.raises(VLMUnavailable, match="cannot connect"):
        client.complete("source", PROMPT)


def test_from_env(monkeypatch) -> None:
    monkeypatch.setenv("STREP_VLM_BASE_URL", "http://localhost:11434/v1")
    monkeypatch.setenv("STREP_VLM_MODEL", "qwen2.5vl")
    monkeypatch.delenv("STREP_VLM_API_KEY", raising=False)
    monkeypatch.setenv("OPENAI_API_KEY", "sk-env")
    monkeypatch.setenv("STREP_VLM_TIMEOUT", "7")
    c = OpenAIClient.from_env()
    assert (c.base_url, c.model, c.api_key, c.timeout) == (
        "http://localhost:11434/v1",
        "qwen2.5vl",
        "sk-env",
        7.0,
    )
    assert OpenAIClient.from_env(model="flag-model").model == "flag-model"
    monkeypatch.delenv("STREP_VLM_MODEL")
    with pytest.raises(VLMError, match="STREP_VLM_MODEL"):
        OpenAIClient.from_env()


def test_base_url_needs_a_scheme() -> None:
    with pytest.raises(VLMError, match="must start with http"):
        OpenAIClient(model="m", base_url="localhost:8000/v1")


def test_retry_after_forms() -> None:
    assert _retry_after("2.5") == 2.5
    assert _retry_after(None) is None
    assert _retry_after("Wed, 21 Oct 2015 07:28:00 GMT") == 0.0  # in the past
    assert _retry_after("soon") is None


def test_recorded_reply_round_trip_and_missing(tmp_path, vlm) -> None:
    client = RecordedClient(tmp_path)
    with pytest.raises(ReplyMissing, match=r"vlm/source.json: no recorded source reply"):
        client.complete("source", PROMPT)
    path = save_reply(tmp_path, "source", vlm.source_reply())
    assert path == tmp_path / "vlm" / "source.json"
    assert [p.name for p in (tmp_path / "vlm").iterdir()] == ["source.json"]  # no temp left
    got = obtain_reply(client, "source", PROMPT, ctx(vlm))
    assert got.origin == str(path) and got.attempts == 1


def test_invalid_recorded_reply_fails_at_once_with_all_errors(tmp_path, vlm) -> None:
    bad = vlm.source_reply()
    bad["grounding"]["manipulated"]["box"] = [15, 10, 5, 30]
    bad["grounding"]["target"]["point"] = [40, 30]
    bad["phases"][1]["frames"] = [25, 49]
    save_reply(tmp_path, "source", bad)
    with pytest.raises(ReplyInvalid) as info:
        obtain_reply(RecordedClient(tmp_path), "source", PROMPT, ctx(vlm), max_retries=5)
    msg = str(info.value)
    assert msg.startswith(f"{tmp_path / 'vlm' / 'source.json'}: invalid source reply")
    assert len(info.value.errors) == 3
    assert "manipulated.box: box [15, 10, 5, 30] must be" in msg
    assert "target.point: 'point' is not a cue" in msg
    assert "gap after phase 'approach'" in msg
    assert "(line " in msg  # schema errors of a recorded file name their line
