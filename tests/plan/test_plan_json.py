"""``dumps_indented`` writes exactly ``json.dumps(..., indent=2)``'s text, faster."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from strep.plan.outputs import dumps_indented, to_jsonable


def _random_tree(rng: np.random.Generator, depth: int) -> object:
    kind = rng.integers(0, 9 if depth < 4 else 5)
    if kind == 0:
        return float(rng.normal() * 10.0 ** rng.integers(-12, 12))
    if kind == 1:
        return int(rng.integers(-(10**12), 10**12))
    if kind == 2:
        return [None, True, False, "", 'ä\u2603\n"q\\', "plain"][rng.integers(0, 6)]
    if kind == 3:
        return [float(x) for x in rng.normal(size=rng.integers(0, 8))]
    if kind == 4:
        return np.array([1.0, math.nan, -math.inf, 2.5])[: rng.integers(0, 5)]
    if kind in (5, 6):
        return {f"k{i}\u00e9": _random_tree(rng, depth + 1) for i in range(rng.integers(0, 5))}
    return [_random_tree(rng, depth + 1) for _ in range(rng.integers(0, 5))]


@pytest.mark.parametrize("seed", range(40))
def test_same_text_as_json_dumps_indent_2(seed: int) -> None:
    obj = to_jsonable(_random_tree(np.random.default_rng(seed), 0))
    assert dumps_indented(obj) == json.dumps(obj, indent=2, allow_nan=False)


def test_edge_values() -> None:
    obj = to_jsonable(
        {
            "floats": [0.0, -0.0, 1e-320, 1.7976931348623157e308, 0.1 + 0.2, 1e16, 5e-324],
            "overflowing sum": [1.7976931348623157e308, 1.7976931348623157e308],
            "nonfinite": [math.nan, math.inf, 1.0],
            "mixed": [1, 1.0, True, None, "x"],
            "empty": {"list": [], "dict": {}, "str": ""},
            "numpy": {"a": np.arange(3), "b": np.float32(0.5), "c": np.bool_(True)},
        }
    )
    assert dumps_indented(obj) == json.dumps(obj, indent=2, allow_nan=False)
    assert dumps_indented([]) == "[]" and dumps_indented(3) == "3"


def test_refuses_what_json_refuses() -> None:
    with pytest.raises(ValueError):
        dumps_indented([math.nan, "x"])
    with pytest.raises(TypeError):
        dumps_indented({1: 2})
