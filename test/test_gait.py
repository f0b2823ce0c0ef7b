"""The one gait implementation: a pattern's targets and per-step ramp, validated at construction."""

from __future__ import annotations

import pytest

from trussbot_core.config import load_scenario
from trussbot_core.gait import GaitError, GaitPattern, GaitPlan

PHASES = (("a", "b"), ("c",))
SHORT = {"a": 0.05, "b": 0.06, "c": 0.07}
LONG = {"a": 0.20, "b": 0.21, "c": 0.22}


def test_targets_contract_the_phase_and_release_the_rest_in_order_of_appearance() -> None:
    g = GaitPattern(PHASES, SHORT, LONG, steps_per_phase=4, ramp_steps=2)
    assert g.tendons == ("a", "b", "c")
    assert g.targets(0) == {"a": 0.05, "b": 0.06, "c": 0.22}
    assert g.targets(3) == g.targets(1) == {"a": 0.20, "b": 0.21, "c": 0.07}
    assert g.targets(None) == LONG


def test_each_phase_ramps_linearly_from_the_last_target_then_holds() -> None:
    g = GaitPattern(PHASES, SHORT, LONG, steps_per_phase=4, ramp_steps=2)
    assert g.ramped(0, start=LONG)["a"] == pytest.approx(0.125)  # half-way from released
    assert g.ramped(1, start=LONG) == pytest.approx(g.targets(0)) == g.ramped(3, start=LONG)
    assert g.ramped(4)["c"] == pytest.approx(0.145) and g.ramped(5) == pytest.approx(g.targets(1))
    assert g.ramped(0) == g.targets(0)  # no start given: phase 0 holds its own targets


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"phases": ()}, "phases"),
        ({"phases": (("a",), ())}, "phases"),
        ({"contracted": {"a": 0.05}}, "contracted"),
        ({"released": {**LONG, "c": float("nan")}}, "released"),
        ({"steps_per_phase": 0}, "steps_per_phase"),
        ({"ramp_steps": 5}, "ramp_steps"),
        ({"ramp_steps": 0}, "ramp_steps"),
    ],
)
def test_an_inconsistent_gait_is_refused_naming_the_field(kwargs: dict[str, object], field: str) -> None:
    args: dict[str, object] = {"phases": PHASES, "contracted": SHORT, "released": LONG, "steps_per_phase": 4, "ramp_steps": 2}
    with pytest.raises(GaitError, match=rf"^{field}: "):
        GaitPattern(**{**args, **kwargs})  # type: ignore[arg-type]


def test_a_plan_puts_the_same_pattern_on_a_clock() -> None:
    gait = load_scenario("ring").gait
    assert gait is not None
    plan = GaitPlan(gait, step_duration=2.4, cycles=1)
    assert plan.targets(2) == gait.targets(2) and plan.tendons == gait.tendons
    with pytest.raises(GaitError, match="step_duration"):
        GaitPlan(gait, step_duration=0.0)
