"""Optimizer settings by part: grouped and flat input, named errors, flat reads."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from strep.optimize.settings import FLAT_KEYS, OptimizerSettings


def test_flat_and_grouped_input_give_the_same_settings() -> None:
    flat = OptimizerSettings(w_table=2.0, lambda_p=5.0, osqp_eps_abs=1e-6, max_knots=50)
    grouped = OptimizerSettings(
        terms={"table": {"weight": 2.0}, "position": {"lambda_p": 5.0}},
        qp={"eps_abs": 1e-6},
        problem={"max_knots": 50},
    )
    assert flat == grouped
    assert flat.terms.table.weight == 2.0 and flat.w_table == 2.0  # flat keys stay readable


def test_every_flat_key_reads_its_grouped_default() -> None:
    s = OptimizerSettings()
    for key, path in FLAT_KEYS.items():
        value = s
        for part in path:
            value = getattr(value, part)
        assert getattr(s, key) == value, key
    assert len(FLAT_KEYS) == len(set(FLAT_KEYS.values()))  # one home per flat key


@pytest.mark.parametrize(
    ("bad", "words"),
    [
        ({"lambda_pp": 1}, ["'lambda_pp'", "did you mean 'lambda_p'"]),
        ({"terms": {"table": {"wieght": 1}}}, ["terms.table.wieght"]),
        ({"w_table": 1, "terms": {"table": {"weight": 2}}}, ["'w_table' given twice"]),
        ({"terms": {"jerk": {"weight": -1}}}, ["terms.jerk.weight"]),
    ],
)
def test_bad_settings_are_named(bad, words) -> None:
    with pytest.raises(ValidationError) as exc:
        OptimizerSettings.model_validate(bad)
    text = str(exc.value)
    for w in words:
        assert w in text, text


def test_updated_validates_and_keeps_the_rest() -> None:
    s = OptimizerSettings(w_table=3.0)
    u = s.updated(grasp_tol_rot_rad=0.05)
    assert u.terms.grasp.tol_rot_rad == 0.05 and u.terms.table.weight == 3.0
    with pytest.raises(ValidationError):
        s.updated(grasp_tol_rot_rad=-1.0)
    with pytest.raises(AttributeError):
        _ = s.no_such_setting
