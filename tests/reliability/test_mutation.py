"""Hypothesis-driven mutation of valid inputs, one property per loader: a mutated file
is either read or refused with a ``StrepInputError`` that names it, never another
exception (which the CLI would turn into exit 3).

Mutations: bytes (truncate, flip, delete or duplicate a span), arrays (change a dtype,
delete a key, write NaN/inf, change a shape) and mappings (delete a key, set a value to
NaN, null, a string, a nested list). Example counts stay small (``EXAMPLES``) so the
suite stays fast; raise them with ``STREP_MUTATION_EXAMPLES=500``.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import tempfile
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from reliability_support import Good

from strep.errors import StrepInputError

EXAMPLES = int(os.environ.get("STREP_MUTATION_EXAMPLES", "12"))
PROPERTY = settings(
    max_examples=EXAMPLES,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


# ------------------------------------------------------------------ mutations


@st.composite
def byte_mutation(draw: st.DrawFn, data: bytes) -> bytes:
    n = len(data)
    kind = draw(st.sampled_from(["truncate", "flip", "delete", "duplicate", "zero"]))
    i = draw(st.integers(0, max(n - 1, 0)))
    j = draw(st.integers(i, min(n, i + 4096)))
    if kind == "truncate":
        return data[:i]
    if kind == "flip":
        mask = draw(st.integers(1, 255))
        return data[:i] + bytes([data[i] ^ mask]) + data[i + 1 :] if n else b"\x00"
    if kind == "delete":
        return data[:i] + data[j:]
    if kind == "duplicate":
        return data[:j] + data[i:j] + data[j:]
    return data[:i] + bytes(j - i) + data[j:]


BAD_VALUES = [float("nan"), float("inf"), -1e308, None, "x", [], [[1, 2]], {"a": 1}, True, 0]


@st.composite
def mapping_mutation(draw: st.DrawFn, data: Any) -> Any:
    """Delete a key or replace a value somewhere in nested JSON-like ``data``."""
    data = json.loads(json.dumps(data))
    node = data
    for _ in range(draw(st.integers(0, 4))):
        children = list(node.items()) if isinstance(node, dict) else list(enumerate(node))
        children = [(k, v) for k, v in children if isinstance(v, dict | list) and v]
        if not children:
            break
        node = draw(st.sampled_from(children))[1]
    keys = list(node) if isinstance(node, dict) else list(range(len(node)))
    if not keys:
        return data
    key = draw(st.sampled_from(keys))
    if isinstance(node, dict) and draw(st.booleans()):
        del node[key]
    else:
        node[key] = draw(st.sampled_from(BAD_VALUES))
    return data


@st.composite
def array_mutation(draw: st.DrawFn, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    out = dict(arrays)
    key = draw(st.sampled_from(sorted(out)))
    kind = draw(st.sampled_from(["dtype", "delete", "nan", "inf", "shape", "scalar", "empty"]))
    a = out[key]
    if kind == "delete":
        del out[key]
    elif kind == "dtype":
        dt = draw(st.sampled_from([np.int8, np.uint16, np.float16, np.complex64, np.bool_, "U3"]))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            out[key] = a.astype(dt)
    elif kind in ("nan", "inf") and a.size and np.issubdtype(a.dtype, np.floating):
        b = a.copy().reshape(-1)
        b[draw(st.integers(0, b.size - 1))] = np.nan if kind == "nan" else np.inf
        out[key] = b.reshape(a.shape)
    elif kind == "shape" and a.ndim:
        out[key] = a.reshape(-1)[: max(a.size - 1, 0)]
    elif kind == "scalar":
        out[key] = np.float64(draw(st.sampled_from([0.0, -1.0, np.nan, 1e300])))
    else:
        out[key] = np.zeros((0, *a.shape[1:]), a.dtype)
    return out


# ------------------------------------------------------------------ harness


@contextmanager
def scratch() -> Iterator[Path]:
    d = Path(tempfile.mkdtemp(prefix="strep-mutation-"))
    try:
        yield d
    finally:
        shutil.rmtree(d, ignore_errors=True)


def refused_or_read(fn: Callable[[], object], names: str) -> None:
    """``fn()`` returns, or raises StrepInputError naming ``names``; nothing else."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # numpy noise must not leak either
        try:
            fn()
        except StrepInputError as exc:
            assert names in str(exc), f"{names} not named in: {exc}"


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def npz_arrays(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


# ------------------------------------------------------------------ scene files


@pytest.mark.parametrize("name", ["rgb.png", "depth.png", "camera.yaml", "instruction.txt"])
@PROPERTY
@given(data=st.data())
def test_scene_file_bytes(good_base: Good, name: str, data: st.DataObject) -> None:
    from strep.scene import load_scene

    original = (good_base.deploy / name).read_bytes()
    mutated = data.draw(byte_mutation(original))
    with scratch() as d:
        shutil.copytree(good_base.deploy, d / "s")
        (d / "s" / name).write_bytes(mutated)
        refused_or_read(lambda: load_scene(d / "s"), name)


@PROPERTY
@given(data=st.data())
def test_camera_yaml_values(good_base: Good, data: st.DataObject) -> None:
    from ruamel.yaml import YAML

    from strep.scene.io import load_camera

    cam = YAML(typ="safe").load((good_base.deploy / "camera.yaml").read_text())
    mutated = data.draw(mapping_mutation(cam))
    with scratch() as d:
        (d / "camera.yaml").write_text(json.dumps(mutated))  # JSON is YAML (NaN as NaN)
        refused_or_read(lambda: load_camera(d / "camera.yaml"), "camera.yaml")


# ------------------------------------------------------------------ npz files


@pytest.mark.parametrize("which", ["flow", "trajectory"])
@PROPERTY
@given(data=st.data())
def test_npz_arrays_and_bytes(good_base: Good, which: str, data: st.DataObject) -> None:
    from strep.motion.flow import load_flow
    from strep.skill.trajectory import load_trajectory

    src = good_base.source / "flow.npz" if which == "flow" else good_base.skill / "trajectory.npz"
    loader = load_flow if which == "flow" else load_trajectory
    if data.draw(st.booleans()):
        raw = npz_bytes(data.draw(array_mutation(npz_arrays(src))))
    else:
        raw = data.draw(byte_mutation(npz_bytes(npz_arrays(src))))
    with scratch() as d:
        (d / src.name).write_bytes(raw)
        refused_or_read(lambda: loader(d / src.name), src.name)


# ------------------------------------------------------------------ YAML files


@pytest.mark.parametrize("which", ["skill", "binding", "manifest"])
@PROPERTY
@given(data=st.data())
def test_yaml_files(good_base: Good, which: str, data: st.DataObject) -> None:
    from ruamel.yaml import YAML

    from strep.batch.manifest import load_manifest
    from strep.skill import load_binding, load_skill

    if which == "skill":
        src, load = good_base.skill / "skill.yaml", load_skill
    elif which == "binding":
        src, load = good_base.deploy / "deployment.yaml", load_binding
    else:
        src, load = None, load_manifest
    with scratch() as d:
        if src is None:
            text = json.dumps({"skills": [str(good_base.skill)], "scenes": [str(good_base.deploy)]})
            src = d / "batch.yaml"
        else:
            text = src.read_text(encoding="utf-8")
            if which == "skill":
                shutil.copytree(good_base.skill, d / "skill")
        target = d / "skill" / "skill.yaml" if which == "skill" else d / src.name
        if data.draw(st.booleans()):
            plain = YAML(typ="safe").load(text)
            raw = json.dumps(data.draw(mapping_mutation(plain))).encode()
        else:
            raw = data.draw(byte_mutation(text.encode("utf-8")))
        target.write_bytes(raw)
        refused_or_read(lambda: load(target), target.name)


# ------------------------------------------------------------------ VLM replies


@pytest.mark.parametrize(
    ("kind", "scene"), [("source", "source"), ("deploy", "deploy"), ("grasps", "deploy")]
)
@PROPERTY
@given(data=st.data())
def test_vlm_replies(good_base: Good, kind: str, scene: str, data: st.DataObject) -> None:
    from strep.vlm.validation import parse_json, validate_schema

    path = getattr(good_base, scene) / "vlm" / f"{kind}.json"
    text = path.read_text(encoding="utf-8")
    if data.draw(st.booleans()):
        mutated = json.dumps(data.draw(mapping_mutation(json.loads(text))))
    else:
        mutated = data.draw(byte_mutation(text.encode())).decode("utf-8", "replace")

    def go() -> None:
        _parsed, json_text, errors = parse_json(mutated)
        if not errors:
            validate_schema(kind, json_text, origin=str(path))

    refused_or_read(go, path.name)
