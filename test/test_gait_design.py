"""trussbot derive-gait: a ring layout taken from the eversion path (trussbot_core/gait_design.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from trussbot_core import gait_design as gd
from trussbot_core.config import load_scenario


@pytest.fixture(scope="module")
def short_path() -> tuple[gd.EversionPath, object]:
    """The first 60° of the couple-driven eversion at zero gravity (cheap; same procedure)."""
    base = load_scenario("ring")
    scenario = dataclasses.replace(base, params=base.params.with_overrides(gravity=0.0))
    return gd.eversion_path(scenario, turn_deg=60.0, max_steps=200), scenario


def test_the_couple_everts_the_ring_at_a_steady_pace(short_path) -> None:
    path, _ = short_path
    assert abs(path.twist_deg[-1]) >= 60.0
    steps = np.diff(path.twist_deg)
    assert np.all(np.sign(steps) == np.sign(path.twist_deg[-1]))  # one sense, every step
    assert max(i.max_joint_gap for i in path.infos) < 5e-3  # along the mechanism: joints stay closed
    assert all(i.converged for i in path.infos)


def test_candidates_are_joint_pairs_on_different_modules(short_path) -> None:
    _, scenario = short_path
    pairs, joints = gd.joint_candidates(scenario)
    modules = joints // 4
    assert len(joints) == 62  # a ring of 31 has 2N joints
    for a, b in pairs[::97]:
        assert not set(modules[a]) & set(modules[b])
    lengths = gd.joint_lengths(scenario.q0[None], joints, pairs[:5])[0]
    mid = 0.5 * (scenario.q0[joints[:, 0]] + scenario.q0[joints[:, 1]])
    np.testing.assert_allclose(lengths, np.linalg.norm(mid[pairs[:5, 0]] - mid[pairs[:5, 1]], axis=1))


def test_layout_is_buildable_and_shortens_along_its_fifth(short_path) -> None:
    path, scenario = short_path
    layout = gd.choose_layout(path, scenario)
    assert len(layout) == 10 and sorted(c.phase for c in layout) == sorted(list(range(5)) * 2)
    assert len({c.spool[0] for c in layout}) == 10  # ten distinct motor modules
    joints = scenario.truss.connection_pairs()
    joint_of = {int(v) for pair in joints for v in pair}
    for phase in range(5):
        two = [c for c in layout if c.phase == phase]
        assert two[0].side != two[1].side  # two sides of the triangle
    for c in layout:
        assert 4 * c.spool[0] + c.spool[1] in joint_of  # the spool end sits at a joint
        assert c.contracted < c.start_length <= c.longest + 1e-12
    derived = gd.layout_scenario(scenario, layout, release_margin=0.01)
    assert derived.gait is not None
    for c, t in zip(layout, derived.truss.tendons, strict=True):
        assert derived.gait.released[t.name] == pytest.approx(min(c.longest + 0.01, 0.3))
        assert derived.gait.contracted[t.name] == pytest.approx(c.contracted)
