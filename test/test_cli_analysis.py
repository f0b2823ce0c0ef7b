"""The ``trussbot`` console script: analyze / export / modes, machine-readable output, errors."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from trussbot_core import analysis, cli, config, geometry
from trussbot_core.topology import HARDWARE_SIDE

S = HARDWARE_SIDE
TRUSSBOT = Path(sys.executable).parent / "trussbot"
REQUIRED = {
    "modules", "connections", "rigidity_nullity", "internal_dof", "stiffness_eigenvalues", "zero_modes",
    "zero_tolerance", "rigid_modes", "internal_modes", "max_joint_gap_m", "max_edge_strain",
    "module_regularity_error_m", "timing_s",
}


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def analyze_json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict:
    code, out, err = run(capsys, "analyze", *argv, "--json")
    assert code == 0, err
    assert out.count("\n") == 1, "exactly one JSON object on one line"
    data = json.loads(out)
    assert isinstance(data, dict)
    return data


@pytest.fixture(scope="module")
def ring_report() -> dict:
    """``analyze ring --json`` (the 31-module ring of config/ring31.yaml), run once."""
    return cli.analysis_report(config.load_scenario("ring"))


# ---------------------------------------------------------------------------------------------
# analyze


@pytest.mark.parametrize("n", [4, 10, 40])
def test_analyze_chain_json(capsys: pytest.CaptureFixture[str], n: int) -> None:
    data = analyze_json(capsys, "chain", "--modules", str(n))
    assert set(data) >= REQUIRED
    assert data["modules"] == n and data["connections"] == 2 * n - 3
    assert data["rigidity_nullity"] == 9 and data["internal_dof"] == 3
    assert data["zero_modes"] == 9 and data["rigid_modes"] == 6 and data["internal_modes"] == 3
    w = data["stiffness_eigenvalues"]
    assert len(w) == 12 and w == sorted(w)
    assert all(x < data["zero_tolerance"] for x in w[:9])
    assert w[9] >= 1e4 * data["zero_tolerance"]
    assert data["first_nonzero_eigenvalue"] == w[9] and data["counts_agree"] is True
    assert data["max_joint_gap_m"] < 1e-9 * S and data["max_edge_strain"] < 1e-9
    assert data["module_regularity_error_m"] < 1e-9 * S
    assert data["min_module_distance_m"] is None or data["min_module_distance_m"] > 0
    assert data["config"] == "chain"
    assert set(data["timing_s"]) >= {"load", "nullity", "eigenpairs", "total"}


def test_analyze_json_matches_the_library(capsys: pytest.CaptureFixture[str]) -> None:
    data = analyze_json(capsys, "gripper")
    sc = config.load_scenario("gripper")
    modes = analysis.stiffness_modes(sc.truss, sc.q0, sc.params.k_edge, sc.params.k_joint)
    assert data["rigidity_nullity"] == analysis.rigidity_nullity(sc.truss, sc.q0)
    assert np.allclose(data["stiffness_eigenvalues"][9:], modes.eigenvalues[9:], rtol=1e-10)
    assert data["zero_tolerance"] == pytest.approx(modes.zero_tolerance)
    assert data["tendons"] == 2 and data["side_m"] == S


def test_analyze_two_chain_sees_the_gap_above_12_zero_modes(capsys: pytest.CaptureFixture[str]) -> None:
    data = analyze_json(capsys, "two-chain")
    assert data["rigidity_nullity"] == 12 and data["internal_dof"] == 6
    assert data["zero_modes"] == 12 and (data["rigid_modes"], data["internal_modes"]) == (6, 6)
    assert len(data["stiffness_eigenvalues"]) == 12
    assert data["first_nonzero_eigenvalue"] >= 1e4 * data["zero_tolerance"]
    # modules 4 and 5 share no joint but touch at their free corners
    assert data["min_module_distance_m"] == pytest.approx(0.0, abs=1e-12)


def test_analyze_ring(ring_report: dict) -> None:
    data = ring_report
    assert data["modules"] == 31 and data["connections"] == 62 and data["tendons"] == 10
    assert data["rigidity_nullity"] == 6 and data["internal_dof"] == 0
    assert (data["zero_modes"], data["rigid_modes"], data["internal_modes"]) == (6, 6, 0)
    assert data["stiffness_eigenvalues"][6] >= 1e4 * data["zero_tolerance"]
    assert 0 < data["max_joint_gap_m"] < 1e-3  # 0.81 mm measured (test_geometry: ring gaps)
    assert data["interpenetration_m"] == 0.0
    assert data["max_edge_strain"] < 1e-4
    assert data["module_regularity_error_m"] == pytest.approx(data["max_edge_strain"] * S)
    assert data["interpenetration_m"] == pytest.approx(max(0.0, -data["min_module_distance_m"]))
    json.dumps(data, allow_nan=False)


def test_analyze_named_ring_without_modules_is_ring31(capsys: pytest.CaptureFixture[str], ring_report: dict) -> None:
    data = analyze_json(capsys, "ring")
    assert data["source"].endswith("ring31.yaml") and data["modules"] == 31
    assert data["stiffness_eigenvalues"] == pytest.approx(ring_report["stiffness_eigenvalues"], abs=1e-12)


def test_analyze_yaml_path(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text("truss: {builder: chain, modules: 7}\n")
    data = analyze_json(capsys, str(path))
    assert data["modules"] == 7 and data["rigidity_nullity"] == 9 and data["source"] == str(path)


def test_analyze_long_chain_reports_both_counts(capsys: pytest.CaptureFixture[str]) -> None:
    """At 1,000 modules the softest bending eigenvalue (~2e-10 N/m) is below K's tolerance:
    the rigidity nullity stays 9, K's zero count does not (documented N⁻⁴ limitation)."""
    data = analyze_json(capsys, "chain", "--modules", "1000")
    assert data["rigidity_nullity"] == 9
    assert data["zero_modes"] > 9 and data["counts_agree"] is False
    w = data["stiffness_eigenvalues"]
    assert 1e-10 < w[9] < data["zero_tolerance"]


def test_analyze_table(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "analyze", "chain", "--modules", "6")
    assert code == 0 and err == ""
    assert "rigidity nullity" in out and "zero modes of K" in out
    assert len([line for line in out.splitlines() if line.strip().endswith("zero")]) == 9


# ---------------------------------------------------------------------------------------------
# export


def test_export_json(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out_path = tmp_path / "g.json"
    code, _, err = run(capsys, "export", "gripper", "-o", str(out_path))
    assert code == 0, err
    data = json.loads(out_path.read_text())
    sc = config.load_scenario("gripper")
    assert data["side"] == S and data["modules"] == 8
    v = np.array(data["vertices"])
    assert v.shape == (32, 3) and np.allclose(v, sc.q0)
    assert data["connections"] == sc.truss.connections.tolist()
    for i, a, j, b in data["connections"]:
        assert np.linalg.norm(v[4 * i + a] - v[4 * j + b]) < 1e-9 * S
    names = [t["name"] for t in data["tendons"]]
    assert names == ["close", "open"]
    t0 = data["tendons"][0]
    assert t0["a"] == [1, 1] and t0["b"] == [6, 2]
    assert t0["min_length"] <= t0["length"] <= t0["max_length"]
    assert len(data["module_mass"]) == 8


def test_export_json_with_modules(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out_path = tmp_path / "c.json"
    assert run(capsys, "export", "chain", "--modules", "12", "-o", str(out_path))[0] == 0
    data = json.loads(out_path.read_text())
    q = np.array(data["vertices"])
    assert q.shape == (48, 3)
    assert geometry.module_regularity_error(q, data["side"]) < 1e-9 * S


@pytest.mark.parametrize("ext", [".stl", ".ply", ".glb"])
def test_export_meshes(capsys: pytest.CaptureFixture[str], tmp_path: Path, ext: str) -> None:
    out_path = tmp_path / f"chain{ext}"
    code, _, err = run(capsys, "export", "chain", "--modules", "5", "-o", str(out_path))
    assert code == 0, err
    loaded = trimesh.load(str(out_path), force="mesh", process=False)
    assert isinstance(loaded, trimesh.Trimesh)
    assert len(loaded.faces) == 4 * 5
    # every module is a closed, outward-wound regular tetrahedron of volume s³/(6√2)
    assert loaded.volume == pytest.approx(5 * S**3 / (6 * np.sqrt(2)), rel=1e-5)


def test_mesh_faces_wind_outwards() -> None:
    from trussbot_core import export

    sc = config.load_scenario("chain", 4)
    mesh = export.truss_mesh(sc.truss, sc.q0)
    assert mesh.vertices.shape == (16, 3) and mesh.faces.shape == (16, 3)
    centroids = sc.q0.reshape(4, 4, 3).mean(axis=1)
    for f, normal in zip(mesh.faces, mesh.face_normals, strict=True):
        module = f[0] // 4
        assert {int(x) // 4 for x in f} == {module}
        assert normal @ (mesh.vertices[f].mean(axis=0) - centroids[module]) > 0


def test_export_unknown_extension(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, out, err = run(capsys, "export", "chain", "-o", str(tmp_path / "c.obj"))
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("trussbot: error: ") and "'.obj'" in err and ".glb" in err
    assert not (tmp_path / "c.obj").exists()


def test_export_unwritable(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, _, err = run(capsys, "export", "chain", "-o", str(tmp_path / "missing" / "c.json"))
    assert code == 2 and err.count("\n") == 1 and "cannot write" in err


# ---------------------------------------------------------------------------------------------
# modes


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


def test_modes_png(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out_path = tmp_path / "modes.png"
    code, out, err = run(capsys, "modes", "chain", "--modules", "10", "-o", str(out_path))
    assert code == 0, err
    w, h = _png_size(out_path)
    assert w > 400 and h > 400
    # 2 end hinges + the four-bar mechanism + the softest non-zero mode
    assert "module 0 hinge" in out and "module 9 hinge" in out and "mechanism" in out and "soft mode 1" in out


def test_modes_selection_and_colours() -> None:
    from trussbot_core import plotting

    sc = config.load_scenario("chain", 10)
    p = sc.params
    modes = analysis.stiffness_modes(sc.truss, sc.q0, p.k_edge, p.k_joint, k=16)
    qw = analysis.welded(sc.truss, sc.q0)
    shapes = plotting.select_modes(modes, qw, 6)
    assert [s.eigenvalue for s in shapes[:3]] == [0.0, 0.0, 0.0]
    assert [s.eigenvalue for s in shapes[3:]] == pytest.approx(modes.eigenvalues[9:12].tolist())
    hinge = shapes[0].vector.reshape(10, 12)
    assert np.all(np.linalg.norm(hinge[1:], axis=1) < 1e-8), "the end hinge moves module 0 only"
    for s in shapes[:3]:  # zero modes keep every edge length: all green
        dl = plotting.edge_length_changes(sc.truss, qw, s.vector)
        assert set(plotting.classify_edges(dl, 1.0)) == {"same"}
    dl = plotting.edge_length_changes(sc.truss, qw, shapes[3].vector)
    kinds = set(plotting.classify_edges(dl, 1.0))
    assert {"longer", "shorter"} <= kinds


def test_modes_ring_count(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out_path = tmp_path / "ring.png"
    code, out, err = run(capsys, "modes", "ring", "--modules", "12", "--count", "2", "-o", str(out_path))
    assert code == 0, err
    assert out.count("soft mode") == 2 and "zero mode" not in out


def test_modes_bad_extension(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, _, err = run(capsys, "modes", "chain", "-o", str(tmp_path / "m.gif"))
    assert code == 2 and err.count("\n") == 1 and "'.gif'" in err


# ---------------------------------------------------------------------------------------------
# errors


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["analyze", "missing.yaml"], "missing.yaml: field '<file>': no such file"),
        (["analyze", "chain", "--modules", "0"], "must be a positive integer"),
        (["analyze", "chain", "--modules", "x"], "must be a positive integer"),
        (["analyze", "chain", "--modules", "1"], "field 'truss.modules'"),
        (["analyze"], "required"),
        (["frobnicate"], "invalid choice"),
        ([], "required"),
        (["export", "chain"], "-o/--output"),
        (["modes", "chain", "--count", "0", "-o", "m.png"], "must be a positive integer"),
        (["analyze", "two-chain", "--modules", "5"], "two_chain.yaml: field 'truss.modules'"),
    ],
)
def test_errors_are_one_line_exit_2(capsys: pytest.CaptureFixture[str], argv: list[str], needle: str) -> None:
    code, out, err = run(capsys, *argv)
    assert code == 2
    assert out == ""
    assert err.count("\n") == 1 and err.startswith("trussbot: error: ")
    assert needle in err
    assert "Traceback" not in err


def test_invalid_yaml_file_names_file_and_field(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("truss: {builder: chain, modules: 6, side: -1}\n")
    code, _, err = run(capsys, "analyze", str(bad), "--json")
    assert code == 2 and err.count("\n") == 1
    assert str(bad) in err and "truss.side" in err and "must be > 0.0" in err
    broken = tmp_path / "broken.yaml"
    broken.write_text("truss: [unclosed\n")
    code, _, err = run(capsys, "analyze", str(broken))
    assert code == 2 and err.count("\n") == 1 and "not valid YAML" in err


def test_help_exits_0(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "--help")
    assert code == 0 and "analyze" in out and "export" in out and "modes" in out


# ---------------------------------------------------------------------------------------------
# the installed console script


def test_console_script_subprocess(tmp_path: Path) -> None:
    assert TRUSSBOT.is_file(), f"console script not installed at {TRUSSBOT}"
    done = subprocess.run([str(TRUSSBOT), "analyze", "chain", "--modules", "12", "--json"], capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    data = json.loads(done.stdout)
    assert data["rigidity_nullity"] == 9 and data["zero_modes"] == 9 and data["modules"] == 12
    bad = subprocess.run([str(TRUSSBOT), "export", "chain", "-o", str(tmp_path / "x.obj")], capture_output=True, text=True, timeout=120, check=False)
    assert bad.returncode == 2 and bad.stdout == ""
    assert bad.stderr.count("\n") == 1 and "Traceback" not in bad.stderr
