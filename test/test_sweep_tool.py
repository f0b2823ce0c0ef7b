"""tools/ring_gravity_sweep.py's ``--set NAME=VALUE``: typed as the parameter is and checked as a
configuration's ``params:`` entry, with an argparse error naming it otherwise."""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest

TOOL = Path(__file__).resolve().parents[1] / "tools" / "ring_gravity_sweep.py"


@pytest.fixture(scope="module")
def sweep() -> ModuleType:
    spec = importlib.util.spec_from_file_location("ring_gravity_sweep", TOOL)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    ("text", "expected"),
    [("chord_moves=3", ("chord_moves", 3)), ("gravity=0.981", ("gravity", 0.981)), ("friction=false", ("friction", False)), ("predictor=quadratic", ("predictor", "quadratic"))],
)
def test_a_setting_is_typed_as_its_parameter(sweep: ModuleType, text: str, expected: tuple[str, object]) -> None:
    assert sweep.parse_setting(text) == expected


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("chord_moves=x", "invalid literal"),
        ("chord_moves=-1", "chord_moves: must be ≥ 0"),
        ("gravity=nan", "gravity: must be finite"),
        ("predictor=cubic", "predictor: must be one of"),
        ("friction=maybe", "must be true or false"),
        ("no_such=1", "NAME one of the model parameters"),
        ("gravity", "expected NAME=VALUE"),
    ],
)
def test_a_bad_setting_is_refused_naming_it(sweep: ModuleType, text: str, message: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError, match=message):
        sweep.parse_setting(text)
