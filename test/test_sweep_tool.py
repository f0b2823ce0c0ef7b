"""The tools' model parameters on the command line (tools/ring_gravity_sweep.py ``--set``,
tools/ring_layout_search.py ``--param``, both ``params.setting_argument``): NAME=VALUE typed as
the parameter is and checked as a configuration's ``params:`` entry, with an argparse error
naming it otherwise."""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest

from trussbot_core.params import setting_argument

TOOLS = Path(__file__).resolve().parents[1] / "tools"


def _tool(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, TOOLS / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    ("text", "expected"),
    [("chord_moves=3", ("chord_moves", 3)), ("gravity=0.981", ("gravity", 0.981)), ("friction=false", ("friction", False)), ("predictor=quadratic", ("predictor", "quadratic"))],
)
def test_a_setting_is_typed_as_its_parameter(text: str, expected: tuple[str, object]) -> None:
    assert setting_argument(text) == expected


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
def test_a_bad_setting_is_refused_naming_it(text: str, message: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError, match=message):
        setting_argument(text)


@pytest.mark.parametrize(("tool", "option"), [("ring_gravity_sweep", "--set"), ("ring_layout_search", "--param")])
def test_each_tool_refuses_a_bad_setting_before_it_runs(tool: str, option: str, capsys: pytest.CaptureFixture[str]) -> None:
    """A bad parameter on either tool's command line ends it with argparse's usage error (exit
    2) naming the parameter and what is wrong, before any simulation."""
    module = _tool(tool)
    with pytest.raises(SystemExit) as ended:
        module.main([option, "chord_moves=-1"])
    assert ended.value.code == 2
    assert "chord_moves: must be ≥ 0" in capsys.readouterr().err
