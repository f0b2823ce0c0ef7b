"""ModelParams validates itself: a wrong type, a non-finite value or one outside its range is
refused at construction, naming the field."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from trussbot_core.params import BOOL_PARAMS, CHOICE_PARAMS, INT_PARAMS, PARAM_NAMES, PARAM_RANGES, ModelParams, ParamError


def bad_values(name: str) -> list[object]:
    """Values ``name`` must refuse, from its declared type and range."""
    if name in BOOL_PARAMS:
        return [1, "yes", None]
    if name in CHOICE_PARAMS:
        return ["nonsense", None]
    out: list[object] = ["1", None, True, math.nan, math.inf]
    lo, hi, inclusive = PARAM_RANGES[name]
    if lo is not None:
        out += [lo - 1] + ([] if inclusive else [lo])
    if hi is not None:
        out += [hi * 2 + 1]
    if name in INT_PARAMS:
        out += [2.5]
    return out


CASES = [(name, value) for name in PARAM_NAMES for value in bad_values(name)]


def test_the_defaults_are_valid_and_every_field_is_checked() -> None:
    ModelParams()
    assert set(PARAM_NAMES) == set(PARAM_RANGES) | set(BOOL_PARAMS) | set(CHOICE_PARAMS)


@pytest.mark.parametrize(("name", "value"), CASES, ids=[f"{n}={v!r}" for n, v in CASES])
def test_a_bad_value_is_refused_naming_its_field(name: str, value: object) -> None:
    with pytest.raises(ParamError, match=rf"^{name}: ") as err:
        ModelParams(**{name: value})  # type: ignore[arg-type]
    assert err.value.name == name
    with pytest.raises(ParamError):
        replace(ModelParams(), **{name: value})


def test_barrier_ranges_must_be_ordered_and_unknown_overrides_are_refused() -> None:
    with pytest.raises(ParamError, match="collision_d_max: must exceed collision_d_min"):
        ModelParams(collision_d_min=3e-3, collision_d_max=2e-3)
    with pytest.raises(ParamError, match="ground_d_max: must exceed ground_d_min"):
        ModelParams(ground_d_min=1e-3, ground_d_max=1e-3)
    with pytest.raises(ParamError, match="k_jiont: is not a model parameter"):
        ModelParams().with_overrides(k_jiont=1.0)
    assert ModelParams().with_overrides(dt=0.01).dt == 0.01
