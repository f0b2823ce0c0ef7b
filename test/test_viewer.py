"""``trussbot view``: loading trajectories and bags, errors, the replay controls, and the page in
a real (headless Chromium) browser for a replay and for ``--live`` -- with the sockets the
viewer holds (127.0.0.1 only)."""

from __future__ import annotations

import json
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from trussbot_core import viewer
from trussbot_core.config import load_scenario
from trussbot_ros.proc_sockets import non_loopback, process_tree_sockets

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
FRAMES = 40


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def ring_motion(frames: int = FRAMES) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The ring scenario, times (F,), q (F, V, 3) (a slow rigid turn), tendon lengths and maximum
    lengths (F, T): tendon 0 is pulled shorter than it is, the others are slack."""
    sc = load_scenario("ring")
    q0 = np.asarray(sc.q0, dtype=float)
    times = 0.05 * np.arange(frames)
    qs = []
    for t in times:
        a = 0.2 * t
        rot = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
        qs.append(q0 @ rot.T)
    q = np.asarray(qs)
    pairs = sc.truss.tendon_pairs()
    lengths = np.linalg.norm(q[:, pairs[:, 1]] - q[:, pairs[:, 0]], axis=2)
    max_l = lengths + 0.01
    max_l[:, 0] = lengths[:, 0] - 2e-5  # 2e-5 m over: gamma_t * 2e-5 = 1 N
    return sc, times, q, lengths, max_l


@pytest.fixture
def run_dir(tmp_path: Path) -> Path:
    """What `trussbot simulate ring --out DIR` writes (trajectory.npz + summary.json), small."""
    sc, times, q, lengths, max_l = ring_motion()
    out = tmp_path / "run"
    out.mkdir()
    np.savez_compressed(out / "trajectory.npz", q=q, times=times, tendon_lengths=lengths, tendon_max_lengths=max_l,
                        phases=np.asarray(["gait"] * len(times)), tendon_names=np.asarray(sc.truss.tendon_names))
    (out / "summary.json").write_text(json.dumps({"experiment": "ring", "config": sc.source}))
    return out


@pytest.fixture
def bag_dir(tmp_path: Path) -> Path:
    from trussbot_ros.offline_bag import write_run_bag

    sc, times, q, lengths, max_l = ring_motion()
    tensions = sc.params.gamma_t * np.maximum(lengths - max_l, 0.0)
    path = tmp_path / "bag"
    write_run_bag(path, sc, times, q, list(zip(max_l, lengths, tensions, strict=True)), markers_every=5)
    return path


# ---------------------------------------------------------------------------------------------
# loading


def test_trajectory_frames_topology_and_tensions(run_dir: Path) -> None:
    f = viewer.load_frames(run_dir)
    sc = load_scenario("ring")
    assert f.q.shape == (FRAMES, sc.truss.n_vertices, 3) and len(f.times) == FRAMES
    assert np.array_equal(f.topology.tendon_pairs, sc.truss.tendon_pairs())
    assert f.tensions is not None and f.tensions.shape == (FRAMES, len(sc.truss.tendon_names))
    assert np.allclose(f.tensions[:, 0], 1.0, rtol=1e-3) and np.all(f.tensions[:, 1:] == 0.0)
    assert viewer.load_frames(run_dir / "trajectory.npz").q.shape == f.q.shape
    # without summary.json the ring is recognised by its vertex count and tendon names
    (run_dir / "summary.json").unlink()
    g = viewer.load_frames(run_dir)
    assert np.array_equal(g.topology.tendon_pairs, sc.truss.tendon_pairs()) and not g.notes


def test_bag_frames_pairs_from_markers_and_tensions(bag_dir: Path) -> None:
    f = viewer.load_frames(bag_dir)
    sc = load_scenario("ring")
    assert f.q.shape == (FRAMES, sc.truss.n_vertices, 3)
    assert f.topology.source == "truss/markers"
    assert np.array_equal(f.topology.tendon_pairs, sc.truss.tendon_pairs())
    assert f.tensions is not None and np.allclose(f.tensions[:, 0], 1.0, rtol=1e-3)
    mcap = next(bag_dir.glob("*.mcap"))
    assert viewer.load_frames(mcap).q.shape == f.q.shape   # the .mcap file of the bag


def test_bag_under_a_namespace(tmp_path: Path) -> None:
    from trussbot_ros import conversions as conv
    from trussbot_ros.offline_bag import open_writer, typestore

    sc, times, q, *_ = ring_motion(5)
    store = typestore()
    factory = conv.RosbagsMessages(store)
    path = tmp_path / "ns_bag"
    writer = open_writer(path)
    conn = writer.add_connection("/robot1/truss/vertices", "sensor_msgs/msg/PointCloud2", typestore=store)
    for t, qk in zip(times, q, strict=True):
        ns = conv.seconds_to_ns(float(t))
        writer.write(conn, ns, store.serialize_cdr(conv.pointcloud2(factory, qk, ns), "sensor_msgs/msg/PointCloud2"))
    writer.close()
    f = viewer.load_frames(path)                          # the only robot in the bag
    assert f.q.shape == (5, sc.truss.n_vertices, 3)
    assert np.allclose(f.q, q, atol=1e-6)                 # float32 on the wire
    assert viewer.load_frames(path, namespace="robot1").q.shape == f.q.shape
    with pytest.raises(viewer.ViewerError, match=r"no /robot2/truss/vertices topic under namespace /robot2 .*/robot1"):
        viewer.load_frames(path, namespace="/robot2")


def test_bad_input_is_a_one_line_error(tmp_path: Path, run_dir: Path) -> None:
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    other = tmp_path / "empty_dir"
    other.mkdir()
    wrong = tmp_path / "wrong.npz"
    np.savez(wrong, q=np.zeros((3, 5, 3)), times=np.zeros(3))
    cases = {
        (str(tmp_path / "missing"),): "no such file or directory",
        (str(bad),): "not a readable trajectory.npz",
        (str(other),): "neither a trajectory",
        (str(wrong),): "expected (S, 4N, 3)",
        (str(run_dir), "--port", "0"): "--port: must be a port number 1..65535, got 0",
        (str(run_dir), "--port", "http"): "must be a port number",
        (str(run_dir), "--host", "example.invalid"): "--host 'example.invalid': give an IP address",
        (str(run_dir), "--live"): "give a PATH to replay, or --live (not both)",
        (str(run_dir), "--config", str(tmp_path / "none.yaml")): "--config",
    }
    for args, message in cases.items():
        r = subprocess.run([str(BIN / "trussbot"), "view", *args], capture_output=True, text=True, timeout=120)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and message in r.stderr, (args, r.stderr)
        assert len([ln for ln in lines if "error" in ln]) == 1 and "Traceback" not in r.stderr, (args, r.stderr)


def test_port_in_use_is_a_one_line_error(run_dir: Path) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = subprocess.run([str(BIN / "trussbot"), "view", str(run_dir), "--port", str(port)],
                           capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert f"--port {port}: 127.0.0.1:{port} is in use (choose another --port)" in r.stderr


def test_player_plays_pauses_and_loops(run_dir: Path) -> None:
    frames = viewer.load_frames(run_dir)
    server = viewer.start_server("127.0.0.1", free_port(), "test")
    try:
        player = viewer.Player(server, frames, speed=1.0)
        assert player.playing and int(player.slider.value) == 0
        player.tick(0.5)                                   # 0.5 s at 1x: frame 10 (dt 0.05 s)
        assert int(player.slider.value) == 10 and player.time_text.value == "0.50"
        player.speed.value = "4"
        player.tick(0.25)                                  # +1.0 s of simulated time
        assert int(player.slider.value) == 30
        player.tick(1.0)                                   # past the end: loops to the start
        assert int(player.slider.value) == 0 and player.playing
        player.loop.value = False
        player.tick(10.0)                                  # past the end, no loop: stops at the last frame
        assert int(player.slider.value) == FRAMES - 1 and not player.playing
        player.slider.value = 5                            # scrubbing while paused
        player.tick(1.0)
        assert int(player.slider.value) == 5 and player.sim_time == pytest.approx(0.25)
    finally:
        server.stop()


# ---------------------------------------------------------------------------------------------
# in a browser


def chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def screenshot(url: str, out: Path, budget_ms: int = 10000) -> np.ndarray:
    """Headless Chromium's screenshot of ``url`` (software WebGL), as an (H, W, 3) float array.
    Every host name but 127.0.0.1 fails to resolve: the page must come from this machine only."""
    exe = chromium()
    if exe is None:
        pytest.skip("headless Chromium not found (install it: bash scripts/install-browser.sh)")
    cmd = [exe, "--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
           "--hide-scrollbars", "--mute-audio", "--no-first-run", "--disable-extensions",
           "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1", f"--user-data-dir={out.parent / 'chromium'}",
           f"--screenshot={out}", "--window-size=1280,800", f"--virtual-time-budget={budget_ms}", url]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    assert out.exists(), f"no screenshot (exit {r.returncode}): {r.stderr[-1500:]}"
    import matplotlib.image

    return np.asarray(matplotlib.image.imread(out))[..., :3]


def truss_pixels(img: np.ndarray) -> dict[str, float]:
    """Shares of the 3D view (left 70 %: the control panel is top right) in the truss colours:
    the translucent blue faces, dark edges/joints, and the beige ground."""
    view = img[:, : int(0.7 * img.shape[1])]
    r, g, b = view[..., 0], view[..., 1], view[..., 2]
    blue = (b > r + 0.12) & (b > g + 0.05)
    dark = (r < 0.45) & (g < 0.45) & (b < 0.5)
    ground = (r > g) & (g > b + 0.02) & (r > 0.6) & (r - b < 0.2)
    n = r.size
    return {"blue": float(blue.sum() / n), "dark": float(dark.sum() / n), "ground": float(ground.sum() / n)}


def loaded_truss_pixels(url: str, out: Path, loaded: Callable[[dict[str, float]], bool],
                        attempts: int = 3) -> dict[str, float]:
    """:func:`truss_pixels` of a screenshot of ``url`` once the page has loaded: a fresh browser
    up to ``attempts`` times while ``loaded`` (the test's own criterion) does not hold yet. The
    scene and its controls arrive over viser's websocket, which Chromium's virtual time does not
    wait for: one CI screenshot caught the truss drawn but still washed out and the control panel
    empty (blue 0.0002, ground 0.0005). Every attempt's shares are printed."""
    shares: dict[str, float] = {}
    for attempt in range(1, attempts + 1):
        shares = truss_pixels(screenshot(url, out))
        print(f"pixel shares (attempt {attempt}): {shares}")
        if loaded(shares):
            break
    return shares


@pytest.fixture
def viewer_proc(tmp_path: Path) -> Iterator[Any]:
    procs: list[subprocess.Popen[str]] = []

    def start(args: list[str], env: dict[str, str] | None = None) -> tuple[subprocess.Popen[str], str]:
        proc = subprocess.Popen([str(BIN / "trussbot"), "view", *args], stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, env=env, start_new_session=True)
        procs.append(proc)
        assert proc.stdout is not None
        deadline = time.monotonic() + 120
        seen = []
        for line in proc.stdout:  # "trussbot view: open http://127.0.0.1:PORT  (Ctrl-C stops)"
            seen.append(line)
            if line.startswith("trussbot view: open "):
                return proc, line.split()[3]
            assert time.monotonic() < deadline, "".join(seen)
        pytest.fail(f"trussbot view exited ({proc.wait()}):\n{''.join(seen)}")

    yield start
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def test_replay_page_shows_the_truss_in_chromium(run_dir: Path, tmp_path: Path, viewer_proc: Any) -> None:
    if chromium() is None:
        pytest.skip("headless Chromium not found (install it: bash scripts/install-browser.sh)")
    port = free_port()
    proc, url = viewer_proc([str(run_dir), "--port", str(port)])
    assert url == f"http://127.0.0.1:{port}"
    sockets = process_tree_sockets(proc.pid)
    print(f"\ntrussbot view sockets: {', '.join(map(str, sockets))}")
    assert any(s.proto == "tcp" and s.port == port and s.state == "0A" for s in sockets), sockets
    assert not non_loopback(sockets), [str(s) for s in non_loopback(sockets)]
    def shows_the_truss(shares: dict[str, float]) -> bool:
        return shares["blue"] > 0.01 and shares["dark"] > 0.001 and shares["ground"] > 0.05

    shares = loaded_truss_pixels(url, tmp_path / "replay.png", shows_the_truss)
    assert shows_the_truss(shares), shares
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) == 0


def test_blank_page_fails_the_pixel_check(tmp_path: Path) -> None:
    """The pixel check can fail: a page without the truss (viser with an empty scene)."""
    if chromium() is None:
        pytest.skip("headless Chromium not found (install it: bash scripts/install-browser.sh)")
    port = free_port()
    server = viewer.start_server("127.0.0.1", port, "empty")
    try:
        shares = truss_pixels(screenshot(f"http://127.0.0.1:{port}", tmp_path / "empty.png", budget_ms=5000))
    finally:
        server.stop()
    assert shares["blue"] < 0.002, shares


def test_live_page_follows_sim_node_in_a_namespace(tmp_path: Path, ros_env: dict[str, str], viewer_proc: Any) -> None:
    if chromium() is None:
        pytest.skip("headless Chromium not found (install it: bash scripts/install-browser.sh)")
    ns = "/robot7"
    # sim_node publishes in its namespace (relative names), or absolute names remapped into it
    remaps = ["-r", f"__ns:={ns}", "-r", f"/truss/vertices:={ns}/truss/vertices", "-r", f"/tendon_state:={ns}/tendon_state"]
    log = (tmp_path / "sim_node.log").open("wb")
    sim = subprocess.Popen([str(BIN / "sim_node"), "--ros-args", "-p", "stats_period:=0.0", *remaps],
                           stdout=log, stderr=subprocess.STDOUT, env=ros_env, start_new_session=True)
    log.close()
    try:
        port = free_port()
        proc, url = viewer_proc(["--live", "--namespace", ns, "--port", str(port)], env=ros_env)
        time.sleep(3.0)  # first messages
        def shows_the_truss(shares: dict[str, float]) -> bool:
            return shares["blue"] > 0.01 and shares["dark"] > 0.001

        shares = loaded_truss_pixels(url, tmp_path / "live.png", shows_the_truss)
        sockets = process_tree_sockets(proc.pid)
        print(f"trussbot view --live sockets: {', '.join(map(str, sockets))}")
        assert any(s.proto == "tcp" and s.port == port for s in sockets)
        assert any(s.proto == "udp" for s in sockets)          # its DDS participant
        assert not non_loopback(sockets), [str(s) for s in non_loopback(sockets)]
        assert sim.poll() is None, (tmp_path / "sim_node.log").read_text()
        assert shows_the_truss(shares), shares
    finally:
        sim.send_signal(signal.SIGINT)
        try:
            sim.wait(timeout=20)
        except subprocess.TimeoutExpired:
            sim.kill()
            sim.wait()
