"""YAML configurations: the shipped ones load; every invalid file gets one ConfigError naming the
file, the field and what is allowed."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

from trussbot_core import config, geometry, topology
from trussbot_core.config import ConfigError, load_scenario
from trussbot_core.params import ModelParams

S = topology.HARDWARE_SIDE

CHAIN6 = """
truss: {builder: chain, modules: 6}
"""

TENDON = "tendons:\n  - {name: t1, a: [0, 0], b: [5, 3], min_length: 0.01, max_length: 0.3}\n"


def write(tmp_path: Path, text: str, name: str = "case.yaml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


# ---------------------------------------------------------------------------------------------
# shipped and named configurations


def test_config_dir_has_the_shipped_files() -> None:
    for name in ("gripper.yaml", "two_chain.yaml", "ring31.yaml"):
        assert (config.CONFIG_DIR / name).is_file()


def test_gripper() -> None:
    sc = load_scenario("gripper")
    assert sc.truss.n_modules == 8 and sc.truss.n_connections == 13
    assert sc.truss.tendon_names == ["close", "open"]
    # motor modules (1: close, 2: open) carry a servo: passive mass + MOTOR_EXTRA_MASS
    assert sc.truss.module_mass[1] == pytest.approx(config.PASSIVE_MODULE_MASS + config.MOTOR_EXTRA_MASS)
    assert sc.truss.module_mass[2] == pytest.approx(config.PASSIVE_MODULE_MASS + config.MOTOR_EXTRA_MASS)
    assert sc.truss.module_mass[0] == pytest.approx(config.PASSIVE_MODULE_MASS)
    assert sc.params.gravity == 0.0 and sc.params.ground is False
    assert sc.experiment == "gripper"
    assert geometry.module_regularity_error(sc.q0, S) < 1e-9 * S
    assert geometry.connection_gaps(sc.truss, sc.q0).max() < 1e-9 * S
    # a tendon's default length is its current end-to-end distance
    for t in sc.truss.tendons:
        d = np.linalg.norm(sc.q0[sc.truss.vertex(*t.a)] - sc.q0[sc.truss.vertex(*t.b)])
        assert t.length == pytest.approx(min(max(d, t.min_length), t.max_length))


def test_two_chain_config_is_the_two_dof_truss() -> None:
    sc = load_scenario("two-chain")
    ref = topology.two_chain(S)
    assert {tuple(r) for r in sc.truss.connections.tolist()} == {tuple(r) for r in ref.connections.tolist()}
    assert sc.truss.tendon_names == ["left", "right"]


def test_ring31_config() -> None:
    sc = load_scenario("ring")
    assert sc.truss.n_modules == 31 and sc.truss.n_connections == 62
    assert len(sc.truss.tendons) == 10
    assert sc.gait is not None and len(sc.gait.phases) == 5
    targets = sc.gait.targets(0)
    raw = config.load_yaml(config.CONFIG_DIR / "ring31.yaml")["gait"]
    # phase 0 contracts pair 1 and holds every other pair released, as the file says
    assert targets["pair1_a"] == pytest.approx(raw["contracted"]["pair1_a"])
    assert targets["pair2_a"] == pytest.approx(raw["released"]["pair2_a"])
    assert sc.gait.targets(5) == targets  # phases wrap around
    assert load_scenario("ring31").truss.n_modules == 31
    # placed on the ground: lowest vertex half the ground barrier range above z = 0
    assert sc.q0[:, 2].min() == pytest.approx(0.5 * sc.params.ground_d_max)


def test_builtin_chain_and_ring_with_modules() -> None:
    sc = load_scenario("chain")
    assert sc.truss.n_modules == 8 and sc.source == "<chain>"
    sc = load_scenario("chain", 13)
    assert sc.truss.n_modules == 13 and sc.truss.n_connections == 23
    assert sc.params == ModelParams()
    sc = load_scenario("ring", 12, allow_overlap=True)
    assert sc.truss.n_modules == 12 and sc.truss.n_connections == 24 and not sc.truss.tendons
    # no closed start relaxes into a 12-module ring without overlapping modules: refused for simulation
    with pytest.raises(ConfigError, match=r"truss\.modules.*no non-overlapping prestressed ring of 12"):
        load_scenario("ring", 12)
    sc = load_scenario("ring", 40)
    assert sc.truss.n_modules == 40


def test_modules_override_of_a_yaml_file(tmp_path: Path) -> None:
    path = write(tmp_path, CHAIN6)
    assert load_scenario(str(path), 9).truss.n_modules == 9


def test_full_yaml(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        """
        name: demo
        description: every section
        experiment: gripper
        truss: {builder: chain, modules: 6, side: 0.05, modules_per_turn: 12}
        mass: {module: 0.03, overrides: {2: 0.05}}
        tendons:
          - {name: t1, a: [0, 0], b: [5, 3], length: 0.1, min_length: 0.01, max_length: 0.3}
        params: {mu: 0.3, friction: false}
        placement: {ground: false}
        gait: {steps_per_phase: 7, phases: [[t1]], contracted: {t1: 0.05}, released: {t1: 0.2}}
        """,
    )
    sc = load_scenario(str(path))
    assert sc.name == "demo" and sc.source == str(path)
    assert sc.truss.side == 0.05
    assert geometry.screw_of(sc.q0, 0).modules_per_turn == pytest.approx(12.0, abs=1e-8)
    assert sc.truss.module_mass.tolist() == [0.03, 0.03, 0.05, 0.03, 0.03, 0.03]
    assert sc.truss.tendons[0].length == 0.1
    assert sc.params.mu == 0.3 and sc.params.friction is False
    assert sc.gait is not None and sc.gait.steps_per_phase == 7
    assert sc.gait.targets(0) == {"t1": 0.05}


def test_remove_connections_gives_the_two_dof_truss(tmp_path: Path) -> None:
    path = write(tmp_path, "truss: {builder: chain, modules: 10, remove_connections: [[4, 2, 5, 1]]}\n")
    sc = load_scenario(str(path))
    ref = topology.two_chain(S)
    assert {tuple(r) for r in sc.truss.connections.tolist()} == {tuple(r) for r in ref.connections.tolist()}


def test_add_connections_closes_the_new_joint(tmp_path: Path) -> None:
    # join the two free corners at the start of a 6-chain: (0, v0) and (1, v0)
    path = write(tmp_path, "truss: {builder: chain, modules: 6, add_connections: [[0, 0, 1, 0]]}\nplacement: {ground: false}\n")
    sc = load_scenario(str(path))
    assert sc.truss.n_connections == 10
    gaps = geometry.connection_gaps(sc.truss, sc.q0)
    assert gaps[-1] < 0.1 * np.linalg.norm(geometry.helix_chain_vertices(6, S)[0] - geometry.helix_chain_vertices(6, S)[4])


# ---------------------------------------------------------------------------------------------
# every error path

CASES: list[tuple[str, str, str, str]] = [
    # (id, yaml, field, text that says what is allowed / what is wrong)
    ("top-level-not-mapping", "- 1\n- 2\n", "<top level>", "must be a mapping"),
    ("unknown-top-level-key", CHAIN6 + "colour: red\n", "<top level>", "allowed:"),
    ("truss-not-mapping", "truss: [1, 2]\n", "truss", "must be a mapping"),
    ("unknown-truss-key", "truss: {builder: chain, colour: red}\n", "truss", "allowed:"),
    ("unknown-builder", "truss: {builder: star}\n", "truss.builder", "must be one of ['chain', 'ring', 'two-chain']"),
    ("modules-not-integer", "truss: {builder: chain, modules: eight}\n", "truss.modules", "must be an integer"),
    ("modules-bool", "truss: {builder: chain, modules: true}\n", "truss.modules", "must be an integer"),
    ("chain-too-short", "truss: {builder: chain, modules: 1}\n", "truss.modules", "must be in [2, 100000]"),
    ("ring-too-short", "truss: {builder: ring, modules: 4}\n", "truss.modules", "must be in [5, 100000]"),
    ("two-chain-modules", "truss: {builder: two-chain, modules: 12}\n", "truss.modules", "exactly 10 modules"),
    ("side-zero", "truss: {builder: chain, side: 0}\n", "truss.side", "must be > 0.0"),
    ("side-negative", "truss: {builder: chain, side: -0.05}\n", "truss.side", "must be > 0.0"),
    ("side-not-number", "truss: {builder: chain, side: wide}\n", "truss.side", "must be a number"),
    ("side-infinite", "truss: {builder: chain, side: .inf}\n", "truss.side", "must be finite"),
    ("modules-per-turn-range", "truss: {builder: chain, modules_per_turn: 30}\n", "truss.modules_per_turn", "must be <= 22.2"),
    ("psi-range", "truss: {builder: chain, psi_odd_deg: 10}\n", "truss.psi_odd_deg", "must be >= 22.3"),
    ("connection-not-list", "truss: {builder: chain, modules: 6, add_connections: 5}\n", "truss.add_connections", "list of [i, a, j, b]"),
    ("connection-not-4", "truss: {builder: chain, modules: 6, add_connections: [[0, 0, 1]]}\n", "truss.add_connections[0]", "must be [i, a, j, b]"),
    ("unknown-module-index", "truss: {builder: chain, modules: 6, add_connections: [[0, 0, 9, 0]]}\n", "truss.add_connections[0][2] (module j)", "must be in [0, 5]"),
    ("negative-module-index", "truss: {builder: chain, modules: 6, add_connections: [[-1, 0, 1, 0]]}\n", "truss.add_connections[0][0] (module i)", "must be in [0, 5]"),
    ("corner-above-3", "truss: {builder: chain, modules: 6, add_connections: [[0, 4, 1, 0]]}\n", "truss.add_connections[0][1] (corner a)", "must be in [0, 3]"),
    ("corner-b-above-3", "truss: {builder: chain, modules: 6, add_connections: [[0, 0, 1, 7]]}\n", "truss.add_connections[0][3] (corner b)", "must be in [0, 3]"),
    ("self-join", "truss: {builder: chain, modules: 6, add_connections: [[2, 0, 2, 1]]}\n", "truss.add_connections[0]", "to itself"),
    ("corner-used-twice", "truss: {builder: chain, modules: 6, add_connections: [[0, 2, 3, 1]]}\n", "truss.add_connections", "used by more than one connection (allowed: one)"),
    ("remove-unknown", "truss: {builder: chain, modules: 6, remove_connections: [[0, 0, 1, 0]]}\n", "truss.remove_connections[0]", "is not a connection of the chain pattern"),
    ("mass-not-mapping", CHAIN6 + "mass: 0.02\n", "mass", "must be a mapping"),
    ("mass-unknown-key", CHAIN6 + "mass: {weight: 1}\n", "mass", "allowed:"),
    ("mass-negative", CHAIN6 + "mass: {module: -1}\n", "mass.module", "must be >= 0.0"),
    ("mass-overrides-type", CHAIN6 + "mass: {overrides: [1, 2]}\n", "mass.overrides", "must map module index to kg"),
    ("mass-override-index", CHAIN6 + "mass: {overrides: {6: 0.03}}\n", "mass.overrides[6] (module)", "must be in [0, 5]"),
    ("tendons-not-list", CHAIN6 + "tendons: {name: t}\n", "tendons", "must be a list"),
    ("tendon-unknown-key", CHAIN6 + "tendons: [{name: t, a: [0, 0], b: [5, 3], colour: red}]\n", "tendons[0]", "allowed:"),
    ("tendon-no-name", CHAIN6 + "tendons: [{a: [0, 0], b: [5, 3]}]\n", "tendons[0].name", "non-empty string"),
    ("tendon-name-number", CHAIN6 + "tendons: [{name: 3, a: [0, 0], b: [5, 3]}]\n", "tendons[0].name", "non-empty string"),
    ("tendon-duplicate", CHAIN6 + "tendons: [{name: t, a: [0, 0], b: [5, 3]}, {name: t, a: [0, 1], b: [5, 2]}]\n", "tendons[1].name", "duplicate"),
    ("tendon-module", CHAIN6 + "tendons: [{name: t, a: [0, 0], b: [6, 3]}]\n", "tendons[0].b[0] (module)", "must be in [0, 5]"),
    ("tendon-corner", CHAIN6 + "tendons: [{name: t, a: [0, 5], b: [5, 3]}]\n", "tendons[0].a[1] (corner)", "must be in [0, 3]"),
    ("tendon-not-pair", CHAIN6 + "tendons: [{name: t, a: 3, b: [5, 3]}]\n", "tendons[0].a", "must be [module, corner]"),
    ("tendon-same-corner", CHAIN6 + "tendons: [{name: t, a: [2, 1], b: [2, 1]}]\n", "tendons[0].b", "two different corners"),
    ("tendon-range", CHAIN6 + "tendons: [{name: t, a: [0, 0], b: [5, 3], min_length: 0.2, max_length: 0.1}]\n", "tendons[0].max_length", "must be > min_length"),
    ("tendon-length", CHAIN6 + "tendons: [{name: t, a: [0, 0], b: [5, 3], length: 0.5, max_length: 0.3}]\n", "tendons[0].length", "must be <= 0.3"),
    ("tendon-length-type", CHAIN6 + "tendons: [{name: t, a: [0, 0], b: [5, 3], length: long}]\n", "tendons[0].length", "must be a number"),
    ("params-not-mapping", CHAIN6 + "params: [1]\n", "params", "must be a mapping"),
    ("params-unknown", CHAIN6 + "params: {k_edgee: 1}\n", "params", "allowed:"),
    ("params-k-edge-zero", CHAIN6 + "params: {k_edge: 0}\n", "params.k_edge", "must be > 0.0"),
    ("params-mu-range", CHAIN6 + "params: {mu: 11}\n", "params.mu", "must be <= 10.0"),
    ("params-dt-negative", CHAIN6 + "params: {dt: -0.01}\n", "params.dt", "must be > 0.0"),
    ("params-type", CHAIN6 + "params: {gravity: strong}\n", "params.gravity", "must be a number"),
    ("params-bool", CHAIN6 + "params: {friction: 1}\n", "params.friction", "must be true or false"),
    ("params-collision-range", CHAIN6 + "params: {collision_d_min: 0.003, collision_d_max: 0.002}\n", "params.collision_d_max", "must exceed collision_d_min"),
    ("params-ground-range", CHAIN6 + "params: {ground_d_max: 0.001, ground_d_min: 0.001}\n", "params.ground_d_max", "must exceed ground_d_min"),
    ("placement-unknown", CHAIN6 + "placement: {floor: true}\n", "placement", "allowed:"),
    ("placement-type", CHAIN6 + "placement: {ground: 5}\n", "placement.ground", "must be true or false"),
    ("gait-not-mapping", CHAIN6 + TENDON + "gait: [1]\n", "gait", "must be a mapping"),
    ("gait-unknown-key", CHAIN6 + TENDON + "gait: {phases: [[t1]], tempo: 3}\n", "gait", "allowed:"),
    ("gait-no-phases", CHAIN6 + TENDON + "gait: {phases: []}\n", "gait.phases", "non-empty list"),
    ("gait-empty-phase", CHAIN6 + TENDON + "gait: {phases: [[]]}\n", "gait.phases[0]", "non-empty list of tendon names"),
    ("gait-unknown-tendon", CHAIN6 + TENDON + "gait: {phases: [[t2]]}\n", "gait.phases[0]", "unknown tendon 't2'; known: ['t1']"),
    ("gait-name-type", CHAIN6 + TENDON + "gait: {phases: [[[1, 2]]]}\n", "gait.phases[0]", "must be strings"),
    ("gait-contracted-type", CHAIN6 + TENDON + "gait: {phases: [[t1]], contracted: 0.1, released: {t1: 0.2}}\n", "gait.contracted", "must map tendon name to length"),
    ("gait-missing-length", CHAIN6 + TENDON + "gait: {phases: [[t1]], contracted: {}, released: {t1: 0.2}}\n", "gait.contracted", "missing tendon 't1'"),
    ("gait-length-range", CHAIN6 + TENDON + "gait: {phases: [[t1]], contracted: {t1: 0.001}, released: {t1: 0.2}}\n", "gait.contracted.t1", "must be >= 0.01"),
    ("gait-steps", CHAIN6 + TENDON + "gait: {phases: [[t1]], contracted: {t1: 0.1}, released: {t1: 0.2}, steps_per_phase: 0}\n", "gait.steps_per_phase", "must be in [1, 10000000]"),
    ("experiment", CHAIN6 + "experiment: walk\n", "experiment", "must be gripper, two-chain or ring"),
]


@pytest.mark.parametrize(("text", "field", "allowed"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_invalid_yaml(tmp_path: Path, text: str, field: str, allowed: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_scenario(str(path))
    err = info.value
    assert err.source == str(path)
    assert err.field == field
    message = str(err)
    assert message.startswith(f"{path}: field '{field}': ")
    assert allowed in message
    assert "\n" not in message


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.yaml"
    with pytest.raises(ConfigError, match="no such file") as info:
        load_scenario(str(path))
    assert info.value.source == str(path) and info.value.field == "<file>"


def test_a_wrong_configuration_name_lists_the_valid_ones() -> None:
    with pytest.raises(ConfigError) as info:
        load_scenario("ringg")
    assert str(info.value) == ("ringg: field '<file>': no such file; a configuration is one of chain, ring, "
                               "gripper, ring-hardware, ring-mm-gravity, ring31, two-chain or the path to a YAML file")


def test_invalid_yaml_syntax(tmp_path: Path) -> None:
    path = write(tmp_path, "truss: {builder: chain\n  modules: [4\n")
    with pytest.raises(ConfigError, match="not valid YAML") as info:
        load_scenario(str(path))
    assert info.value.source == str(path) and info.value.field == "<file>"
    assert "\n" not in str(info.value)


def test_binary_file(tmp_path: Path) -> None:
    path = tmp_path / "bin.yaml"
    path.write_bytes(b"\xff\xfe\x00\x01")
    with pytest.raises(ConfigError, match="cannot be read as UTF-8") as info:
        load_scenario(str(path))
    assert info.value.field == "<file>"


def test_empty_file(tmp_path: Path) -> None:
    path = write(tmp_path, "")
    with pytest.raises(ConfigError, match="must be a mapping") as info:
        load_scenario(str(path))
    assert info.value.field == "<top level>"


def test_modules_override_is_validated(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as info:
        load_scenario(str(write(tmp_path, CHAIN6 + TENDON)), 4)
    assert info.value.field == "tendons[0].b[0] (module)"  # the tendon ends on module 5
    with pytest.raises(ConfigError) as info:
        load_scenario("two-chain", 5)
    assert info.value.field == "truss.modules"


def test_validate_connections_directly() -> None:
    conn = topology.chain(4).connections
    config.validate_connections(conn, 4, "<test>")
    with pytest.raises(ConfigError, match="module index outside"):
        config.validate_connections(conn, 3, "<test>")
    bad = conn.copy()
    bad[0, 1] = 5
    with pytest.raises(ConfigError, match=r"corner outside \[0, 3\]"):
        config.validate_connections(bad, 4, "<test>")


def test_parsing_builds_no_geometry_and_states_what_building_gives(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = config
    data = cfg.load_yaml(cfg.CONFIG_DIR / cfg.NAMED["ring"])
    built = cfg.build_scenario(cfg.parse_config(data, "ring31.yaml"))

    def no_geometry(*args: object, **kwargs: object) -> None:
        raise AssertionError("parse_config built geometry")

    monkeypatch.setattr(geometry, "ring_vertices", no_geometry)
    monkeypatch.setattr(geometry, "helix_chain_vertices", no_geometry)
    monkeypatch.setattr(geometry, "psi_odd_for_modules_per_turn", no_geometry)
    spec = cfg.parse_config(data, "ring31.yaml")
    stated = spec.stated_tendons()
    assert stated is not None and [(t.name, t.min_length, t.max_length) for t in stated] == [
        (t.name, t.min_length, t.max_length) for t in built.truss.tendons
    ]
    assert spec.gait == built.gait and spec.params == built.params
    with pytest.raises(cfg.ConfigError, match=r"field 'params.dt': must be > 0"):
        cfg.parse_config({**data, "params": {"dt": -1.0}}, "ring31.yaml")
