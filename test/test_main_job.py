"""The main job: the twist metric (pure), and one end-to-end ring gait cycle through the four
node processes over DDS on localhost, read back from the recorded bag (~15 s)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from trussbot_core.experiments.ring import edge_angle_series, meridian_angle
from trussbot_core.rigid import regular_template
from trussbot_ros import main_job as mj


def _module_at(radius: float, phi: float, theta: float) -> np.ndarray:
    """A module centred at angle ``phi`` on a horizontal circle, turned by ``theta`` about the
    local tangent (its own centroid): edge v0-v1 starts horizontal, pointing outwards."""
    t = regular_template(1.0)
    e = t[1] - t[0]
    # frame so that edge v0->v1 lies along +x (radial) with no z component
    x = e / np.linalg.norm(e)
    y = np.cross([0.0, 0.0, 1.0], x) if abs(x[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    y /= np.linalg.norm(y)
    z = np.cross(x, y)
    local = t @ np.stack([x, y, z], axis=1)                     # edge along +x
    c, s = math.cos(theta), math.sin(theta)
    turn = np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]])          # about y (tangent), x -> z
    local = local @ turn.T
    rot = np.array([[math.cos(phi), -math.sin(phi), 0], [math.sin(phi), math.cos(phi), 0], [0, 0, 1]])
    return (local @ rot.T) + rot @ np.array([radius, 0.0, 2.0])


def ring_of_modules(theta: float, n: int = 6) -> np.ndarray:
    return np.concatenate([_module_at(5.0, 2 * math.pi * k / n, theta) for k in range(n)])


def test_the_edge_angle_reads_the_turn_about_the_tangent() -> None:
    base = meridian_angle(ring_of_modules(0.0), 0, (0, 1))
    assert base == pytest.approx(0.0, abs=1e-9)
    for theta in (0.3, 1.5, 2.9, -2.0):
        for m in range(6):
            got = meridian_angle(ring_of_modules(theta), m, (0, 1))
            assert got == pytest.approx(theta, abs=1e-9)


def test_unwrapped_twist_over_cycles() -> None:
    thetas = np.linspace(0.0, -4 * math.pi, 201)                # two full turns backwards
    frames = np.stack([ring_of_modules(t) for t in thetas])
    times = np.linspace(0.0, 20.0, 201)
    angles = edge_angle_series(frames, 2, (0, 1))
    np.testing.assert_allclose(angles, thetas, atol=1e-9)
    twist = np.degrees(mj.twist_per_cycle(times, angles, [0.0, 10.0, 20.0]))
    np.testing.assert_allclose(twist, [-360.0, -360.0], atol=1e-6)
    assert mj.twist_per_cycle(times, angles, [0.0]).size == 0


def test_cycle_boundaries_from_gait_status() -> None:
    status = [(0.0, False, 0, 0), (1.0, True, 0, 0), (2.0, True, 0, 3), (3.5, True, 1, 0),
              (4.0, True, 1, 2), (6.0, True, 2, 0), (6.5, False, 2, 0), (7.0, False, 2, 0)]
    assert mj.cycle_boundaries(status) == [1.0, 3.5, 6.0, 6.5]
    assert mj.cycle_boundaries(status, cycles=2) == [1.0, 3.5, 6.0]
    assert mj.cycle_boundaries([(0.0, False, 0, 0)]) == []


def test_cli_help() -> None:
    out = subprocess.run([sys.executable, "-m", "trussbot_ros.main_job", "--help"], capture_output=True,
                         text=True, timeout=60, check=True).stdout
    assert "--cycles" in out and "--rate-factor" in out and "--namespace" in out


def test_setpoint_timeout_option_is_checked() -> None:
    assert mj.parse_args([]).setpoint_timeout == 0.2
    assert mj.parse_args(["--setpoint-timeout", "0"]).setpoint_timeout == 0.0
    for bad in ("-1", "nan", "0.06"):                         # 0.06 s: under two actuation periods
        with pytest.raises(SystemExit):
            mj.parse_args(["--setpoint-timeout", bad])
    argv = mj.node_commands(mj.JobOptions(setpoint_timeout=0.3), Path("bag"))["sim_node"]
    assert "setpoint_timeout:=0.3" in argv


def test_run_main_script_exists_and_is_executable() -> None:
    script = Path(__file__).resolve().parents[1] / "scripts" / "run-main.sh"
    assert os.access(script, os.X_OK)
    text = script.read_text()
    env = (script.parent / "env.sh").read_text()  # sourced: runs setup.sh, keeps DDS local
    assert "source scripts/env.sh" in text and "trussbot_ros.main_job" in text
    assert "scripts/setup.sh" in env and "trussbot_ros.dds_env" in env


def phase_starts(status: list[tuple[float, bool, int, int]], phases: int) -> list[float]:
    """Time of the first running gait_status sample of each phase of the first cycle."""
    first: dict[int, float] = {}
    for t, running, cycle, phase in status:
        if running and cycle == 0:
            first.setdefault(phase, t)
    assert sorted(first) == list(range(phases)), first
    return [first[k] for k in range(phases)]


def test_end_to_end_ring_gait_cycle(tmp_path: Path, ros_domain_id: int) -> None:
    # rate factor 3: the four node processes share 2 cores; faster runs starve the actuation
    # node on a loaded machine (sim_node then holds for its setpoints: setpoint_timeout)
    # in a namespace: the relative topic names move the whole robot (the nodes, the recorder
    # and the job's own node follow it; /clock stays global)
    opts = mj.JobOptions(cycles=1, rate_factor=3.0, out_dir=tmp_path / "job", timeout=400.0, quiet=True,
                         namespace="/robot1")
    result = mj.run_job(opts)
    assert result.returncodes == dict.fromkeys(mj.NODES, 0), (tmp_path / "job" / "logs")
    assert result.twist.twist_deg and all(math.isfinite(v) for v in result.twist.twist_deg)
    assert len(result.twist.boundaries) == 2
    # the ring everts through the nodes as in the core run (ring-mm-gravity, the default config)
    assert abs(result.twist.mean_twist_deg[0]) >= 300.0 and abs(result.twist.twist_deg[0]) >= 300.0, result.twist
    for topic in ("truss/vertices", "tendon_state", "tendon_cmd", "tendon_setpoint", "gait_status"):
        assert result.counts.get(f"/robot1/{topic}", 0) > 0, topic
    assert not any(t.startswith(("/truss", "/tendon", "/gait")) for t in result.counts), result.counts

    # the gait went through the nodes into the simulated truss: from the start of its phase (as
    # gait_status stamps it) to the phase's end plus a second, every pair reaches its contracted
    # length in the simulator's /tendon_state. sim_node holds while actuation_node's setpoints
    # are old (setpoint_timeout), so a starved actuation process cannot cost the tendons time.
    run = mj.read_run(result.bag, "/robot1")
    t0, t1 = result.twist.boundaries
    from trussbot_ros.actuation import load_tendon_config

    gait = load_tendon_config("ring").gait
    starts = phase_starts(run.status, len(gait.phases))
    assert starts[0] == t0
    ends = [*starts[1:], t1]
    index = {n: k for k, n in enumerate(run.tendon_names)}
    for k, pair in enumerate(gait.phases):
        end = ends[k] + 1.0
        window = (run.tendon_times >= starts[k]) & (run.tendon_times <= end)
        for name in pair:
            lowest = run.max_lengths[window, index[name]].min()
            if end <= run.tendon_times[-1]:
                assert lowest == pytest.approx(gait.contracted[name], abs=1e-6), name
            else:  # the recording stops at the cycle's end, while the last pair still winds
                released, contracted = gait.released[name], gait.contracted[name]
                assert lowest < released - 0.5 * (released - contracted), name
    frames = run.frames[(run.times >= t0) & (run.times <= t1)]
    assert np.abs(frames[-1] - frames[0]).max() > 1e-4       # the truss moved

    assert result.plot.is_file() and result.plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((tmp_path / "job" / "summary.json").read_text())
    assert summary["twist"]["twist_deg"] == result.twist.twist_deg
    report = mj.report(result)
    assert "cycle 1:" in report and "real-time factor" in report

    from mcap_ros2.reader import read_ros2_messages

    (mcap_file,) = result.bag.glob("*.mcap")
    topics = {m.channel.topic for m in read_ros2_messages(str(mcap_file))}
    assert {"/robot1/truss/vertices", "/robot1/gait_status", "/robot1/tendon_setpoint"} <= topics
