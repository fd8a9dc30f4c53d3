"""The shared backend registry behind the segmenter, matcher and tracker seams."""

from __future__ import annotations

import pytest

from strep.backends import Backends
from strep.errors import StrepInputError


def _unknown(name: str, available: list[str]) -> StrepInputError:
    return StrepInputError(f"unknown {name!r}; available: {available}")


def test_a_registered_factory_gives_a_new_instance_per_lookup() -> None:
    reg: Backends[list[int]] = Backends(_unknown)
    reg.register("empty", list)
    a, b = reg.get("empty"), reg.get("empty")
    assert a == [] and a is not b
    assert reg.names() == ["empty"]


def test_an_unknown_name_raises_the_seams_error_naming_what_exists() -> None:
    reg: Backends[list[int]] = Backends(_unknown)
    reg.register("b", list)
    reg.register("a", list)
    with pytest.raises(StrepInputError, match=r"unknown 'c'; available: \['a', 'b'\]"):
        reg.get("c")


def test_an_optional_module_that_does_not_import_is_skipped_once() -> None:
    reg: Backends[list[int]] = Backends(_unknown, ("strep._no_such_backend_module",))
    assert reg.names() == []
    reg.register("late", list)
    assert reg.names() == ["late"]


def test_the_seams_list_their_classical_defaults() -> None:
    from strep.grounding.match import DEFAULT_MATCHER, available_matchers
    from strep.grounding.segment import DEFAULT_SEGMENTER, available_segmenters
    from strep.track import DEFAULT_TRACKER, available_trackers

    assert DEFAULT_MATCHER in available_matchers()
    assert DEFAULT_SEGMENTER in available_segmenters()
    assert DEFAULT_TRACKER in available_trackers()
