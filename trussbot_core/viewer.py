"""``trussbot view``: the truss in 3D in a web browser, served from this machine (viser).

::

    trussbot view PATH [--host 127.0.0.1] [--port 8080] [--config CONFIG] [--speed X]
    trussbot view --live [--namespace /robot1] [--config CONFIG] [--host ...] [--port ...]

``PATH`` is what ``trussbot simulate ... --out DIR`` wrote (``DIR`` or ``DIR/trajectory.npz``)
or a rosbag2 (MCAP/SQLite bag directory, or its ``.mcap`` file) written by ``bag_recorder``,
``--bag`` or the main job. The page (http://HOST:PORT) shows the modules as translucent
tetrahedra with their edges, the joints (every vertex), the tendons coloured by tension (grey
slack, green -> yellow -> red at ``--tension-scale`` N) and the ground, with play/pause, a time
slider, the playback speed and looping. ``--live`` follows a running ``sim_node`` instead
(the ``live`` viewer source of trussbot_ros: its ``truss/vertices`` and ``tendon_state``).

The viewer's web client is part of the viser wheel: nothing is fetched from the internet, the
page works offline. The server binds ``--host`` (default 127.0.0.1: only this machine can open
it); ``--host 0.0.0.0`` exposes it to the network, which the user has to ask for. The share
button of viser (a public tunnel) is disabled.

Topology: the vertices are rows of ``q``, module i's corners 4i..4i+3. Tendon vertex pairs and
the tendon stiffness come from the configuration: ``--config``, else the ``config`` recorded in
``summary.json`` next to a trajectory, else a shipped configuration with the same number of
vertices and the same tendon names; for bags also from the ``truss/markers`` tendon segments.

This module imports neither rclpy nor rosbags: bags are read and live topics followed by the
viewer sources trussbot_ros registers (``plugins.VIEWER_SOURCES``), loaded when needed; viser
is imported when serving.
"""

from __future__ import annotations

import errno
import ipaddress
import json
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .plugins import VIEWER_SOURCES, PluginMissing, load_plugin

#: Tetrahedron faces (corner indices of one module), wound outwards for a regular tetrahedron
#: with either handedness (the mesh is drawn double-sided).
FACES = np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]], dtype=np.uint32)
EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]], dtype=np.int64)
FACE_RGB = (64, 115, 217)       # translucent blue, as the RViz markers
EDGE_RGB = (90, 90, 100)
JOINT_RGB = (20, 20, 24)
SLACK_RGB = (150, 150, 150)
GROUND_RGB = (205, 200, 185)
SPEEDS = ("0.1", "0.25", "0.5", "1", "2", "4", "8", "16")
DEFAULT_HOST, DEFAULT_PORT = "127.0.0.1", 8080
#: Wall-clock period of the playback loop, s.
TICK_S = 1.0 / 30.0


class ViewerError(ValueError):
    """Bad input for the viewer (missing or unreadable file, bad port or host, port in use)."""


@dataclass
class Topology:
    """What the vertex stream does not carry: tendon vertex pairs (T, 2), names, stiffness."""

    tendon_pairs: np.ndarray
    tendon_names: list[str]
    gamma_t: float | None = None  # N/m: tensions from lengths (trajectories)
    ground_height: float = 0.0
    source: str = ""


@dataclass
class Frames:
    """A recorded run: ``times`` (F,) s, ``q`` (F, V, 3) m, ``tensions`` (F, T) N or None."""

    times: np.ndarray
    q: np.ndarray
    topology: Topology
    tensions: np.ndarray | None = None
    source: str = ""
    notes: list[str] = field(default_factory=list)

    @property
    def n_vertices(self) -> int:
        return int(self.q.shape[1])


# ---------------------------------------------------------------------------------------------
# topology


def topology_from_scenario(name_or_path: str) -> Topology:
    """Topology of a named configuration or YAML file (ViewerError when it does not load)."""
    from .config import ConfigError, load_scenario

    try:
        sc = load_scenario(name_or_path)
    except (ConfigError, OSError, ValueError) as exc:
        raise ViewerError(f"--config {name_or_path}: {exc}") from None
    return Topology(np.asarray(sc.truss.tendon_pairs(), dtype=np.int64).reshape(-1, 2), list(sc.truss.tendon_names),
                    float(sc.params.gamma_t), float(sc.params.ground_height), str(sc.source))


def guess_topology(n_vertices: int, tendon_names: Sequence[str]) -> Topology | None:
    """The shipped configuration with ``n_vertices`` vertices and these tendon names, if any."""
    from .config import NAMED, ConfigError, load_scenario

    for name in ("ring", "gripper", "two-chain"):
        if name not in NAMED:
            continue
        try:
            sc = load_scenario(name)
        except (ConfigError, OSError, ValueError):
            continue
        if sc.truss.n_vertices == n_vertices and set(tendon_names) <= set(sc.truss.tendon_names):
            return topology_from_scenario(name)
    return None


def reorder_tendons(topo: Topology, names: Sequence[str]) -> Topology:
    """``topo`` with its tendons in the order of ``names`` (those it does not know dropped)."""
    index = {n: k for k, n in enumerate(topo.tendon_names)}
    keep = [index[n] for n in names if n in index]
    return Topology(topo.tendon_pairs[keep].reshape(-1, 2), [topo.tendon_names[k] for k in keep], topo.gamma_t,
                    topo.ground_height, topo.source)


# ---------------------------------------------------------------------------------------------
# loading


def load_trajectory(path: Path, config: str | None = None) -> Frames:
    """``trajectory.npz`` of ``trussbot simulate`` (fields: q, times, tendon_lengths,
    tendon_max_lengths, tendon_names, phases)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError) as exc:
        raise ViewerError(f"{path}: not a readable trajectory.npz ({exc})") from None
    missing = [k for k in ("q", "times") if k not in arrays]
    if missing:
        raise ViewerError(f"{path}: no {' / '.join(missing)} array (not written by trussbot simulate?)")
    q = np.asarray(arrays["q"], dtype=np.float64)
    times = np.asarray(arrays["times"], dtype=np.float64)
    if q.ndim != 3 or q.shape[2] != 3 or q.shape[1] % 4 or len(q) == 0 or len(times) != len(q):
        raise ViewerError(f"{path}: q has shape {q.shape} and times {times.shape}; expected (S, 4N, 3) and (S,), S > 0")
    names = [str(n) for n in arrays.get("tendon_names", np.zeros(0, dtype=str)).tolist()]
    notes: list[str] = []
    topo: Topology | None = None
    if config:
        topo = topology_from_scenario(config)
    else:
        summary = path.parent / "summary.json"
        recorded = None
        if summary.is_file():
            try:
                recorded = json.loads(summary.read_text()).get("config")
            except (OSError, ValueError):
                recorded = None
        if recorded:
            try:
                topo = topology_from_scenario(str(recorded))
            except ViewerError as exc:
                notes.append(f"configuration of summary.json not usable ({exc})")
        if topo is None:
            topo = guess_topology(q.shape[1], names)
    if topo is None:
        notes.append("no configuration found for the tendons (give --config); tendons not drawn")
        topo = Topology(np.zeros((0, 2), dtype=np.int64), [])
    topo = reorder_tendons(topo, names) if names else topo
    tensions = None
    if topo.gamma_t is not None and "tendon_lengths" in arrays and "tendon_max_lengths" in arrays and names:
        lengths = np.asarray(arrays["tendon_lengths"], dtype=np.float64)
        max_l = np.asarray(arrays["tendon_max_lengths"], dtype=np.float64)
        keep = [names.index(n) for n in topo.tendon_names]
        tensions = topo.gamma_t * np.maximum(lengths[:, keep] - max_l[:, keep], 0.0)
    return Frames(times, q, topo, tensions, str(path), notes)


def load_frames(path: str | Path, config: str | None = None, namespace: str = "") -> Frames:
    """A trajectory (``.npz`` or a directory holding ``trajectory.npz``) or a bag (directory
    with ``metadata.yaml`` or an ``.mcap``/``.db3`` file)."""
    p = Path(path)
    if not p.exists():
        raise ViewerError(f"{p}: no such file or directory")
    if p.is_dir() and (p / "trajectory.npz").is_file():
        return load_trajectory(p / "trajectory.npz", config)
    if p.is_file() and p.suffix == ".npz":
        return load_trajectory(p, config)
    is_bag = (p.is_dir() and ((p / "metadata.yaml").is_file() or any(p.glob("*.mcap")) or any(p.glob("*.db3")))) \
        or (p.is_file() and p.suffix in (".mcap", ".db3"))
    if is_bag:
        try:
            load_bag = load_plugin(VIEWER_SOURCES, "bag", "viewing a rosbag2")  # rosbags, no rclpy
        except PluginMissing as exc:
            raise ViewerError(str(exc)) from exc
        frames: Frames = load_bag(p, config=config, namespace=namespace)
        return frames
    raise ViewerError(f"{p}: neither a trajectory (.npz, or a directory with trajectory.npz) nor a rosbag2 "
                      "(directory with metadata.yaml, .mcap, .db3)")


# ---------------------------------------------------------------------------------------------
# host and port


def check_host_port(host: str, port: int) -> None:
    """One-line ViewerError unless ``host:port`` is a valid, free address to serve on."""
    if not 1 <= port <= 65535:
        raise ViewerError(f"--port {port}: must be 1..65535")
    try:
        family = socket.AF_INET6 if isinstance(ipaddress.ip_address(host), ipaddress.IPv6Address) else socket.AF_INET
    except ValueError:
        if host != "localhost":
            raise ViewerError(f"--host {host!r}: give an IP address of this machine, e.g. 127.0.0.1") from None
        family = socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server itself binds
        try:
            s.bind((host, port))
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise ViewerError(f"--port {port}: {host}:{port} is in use (choose another --port)") from None
            if exc.errno == errno.EACCES:
                raise ViewerError(f"--port {port}: not allowed to bind {host}:{port} (ports < 1024 need privileges)") from None
            raise ViewerError(f"--host {host}: cannot bind {host}:{port} ({exc.strerror or exc})") from None


# ---------------------------------------------------------------------------------------------
# drawing


def tension_rgb(tensions: np.ndarray, scale: float) -> np.ndarray:
    """(T, 3) uint8 per tendon: grey when slack, green -> yellow -> red at ``scale`` N."""
    t = np.asarray(tensions, dtype=float)
    s = np.clip(np.where(np.isfinite(t), t, 0.0) / max(float(scale), 1e-12), 0.0, 1.0)
    rgb = np.stack([np.clip(2.0 * s, 0, 1), np.clip(2.0 * (1.0 - s), 0, 1), np.zeros_like(s)], axis=1)
    out = (255 * rgb).astype(np.uint8)
    out[~(t > 0.0)] = SLACK_RGB
    return out


class TrussScene:
    """The truss in a viser scene: faces, edges, joints, tendons, ground; :meth:`show` updates."""

    def __init__(self, server: Any, n_vertices: int, topology: Topology, tension_scale: float = 2.0,
                 reference: np.ndarray | None = None) -> None:
        self.server = server
        self.topology = topology
        self.tension_scale = float(tension_scale)
        n_modules = n_vertices // 4
        base = 4 * np.arange(n_modules, dtype=np.int64)
        self.faces = (base[:, None, None] + FACES[None]).reshape(-1, 3).astype(np.uint32)
        self.edges = (base[:, None, None] + EDGES[None]).reshape(-1, 2)
        q0 = np.zeros((n_vertices, 3)) if reference is None else np.asarray(reference, dtype=float)
        lo, hi = q0.min(axis=0), q0.max(axis=0)
        size = float(max(np.max(hi - lo), 0.05))
        centre = 0.5 * (lo + hi)
        ground = float(topology.ground_height)
        scene = server.scene
        scene.set_up_direction("+z")
        scene.add_grid("/ground", width=2 * size, height=2 * size, plane="xy", cell_size=size / 10,
                       section_size=size / 2, position=(centre[0], centre[1], ground - 1e-4),
                       plane_color=GROUND_RGB, plane_opacity=0.6, cell_color=(170, 165, 150),
                       section_color=(130, 125, 115), shadow_opacity=0.2)
        self.mesh = scene.add_mesh_simple("/truss/faces", q0.astype(np.float32), self.faces, color=FACE_RGB,
                                          opacity=0.45, side="double", flat_shading=True)
        self.edge_lines = scene.add_line_segments("/truss/edges", self._segments(q0, self.edges), EDGE_RGB,
                                                  thickness=size / 250)
        self.joints = scene.add_point_cloud("/truss/joints", q0.astype(np.float32), JOINT_RGB,
                                            point_size=size / 90, point_shape="circle")
        self.tendons = None
        if len(topology.tendon_pairs):
            self.tendons = scene.add_line_segments(
                "/truss/tendons", self._segments(q0, topology.tendon_pairs),
                self._tendon_colours(np.zeros(len(topology.tendon_pairs))), thickness=size / 90)
        look_at = tuple(float(v) for v in centre)
        position = (float(centre[0]) + 0.45 * size, float(centre[1]) - 0.75 * size, float(centre[2]) + 0.55 * size)
        # initial_camera: clients that connect from now on; those already there (live view) are moved
        server.initial_camera.position, server.initial_camera.look_at = position, look_at
        server.initial_camera.up = (0.0, 0.0, 1.0)
        for client in server.get_clients().values():
            client.camera.up_direction = (0.0, 0.0, 1.0)
            client.camera.position, client.camera.look_at = position, look_at

    @staticmethod
    def _segments(q: np.ndarray, pairs: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(np.stack([q[pairs[:, 0]], q[pairs[:, 1]]], axis=1), dtype=np.float32)

    def _tendon_colours(self, tensions: np.ndarray) -> np.ndarray:
        return np.repeat(tension_rgb(tensions, self.tension_scale)[:, None, :], 2, axis=1)

    def show(self, q: np.ndarray, tensions: np.ndarray | None = None) -> None:
        """Draw vertex positions ``q`` (V, 3) m and tendon ``tensions`` (T,) N (None: slack grey)."""
        q = np.asarray(q, dtype=np.float64)
        with self.server.atomic():
            self.mesh.vertices = q.astype(np.float32)
            self.edge_lines.points = self._segments(q, self.edges)
            self.joints.points = q.astype(np.float32)
            if self.tendons is not None:
                self.tendons.points = self._segments(q, self.topology.tendon_pairs)
                t = np.zeros(len(self.topology.tendon_pairs)) if tensions is None else np.asarray(tensions)
                if len(t) == len(self.topology.tendon_pairs):
                    self.tendons.colors = self._tendon_colours(t)


def start_server(host: str, port: int, title: str) -> Any:
    """A viser server on ``host:port`` (checked first: one-line ViewerError when unusable)."""
    check_host_port(host, port)
    import viser

    server = viser.ViserServer(host=host, port=port, label=title, verbose=False)
    if server.get_port() != port:  # viser moves on to the next free port by itself
        server.stop()
        raise ViewerError(f"--port {port}: {host}:{port} was taken while starting (choose another --port)")
    server.gui.configure_theme(show_share_button=False, control_width="medium", dark_mode=False)
    return server


# ---------------------------------------------------------------------------------------------
# replay


class Player:
    """Replay GUI (play/pause, time slider, speed, loop) driving a :class:`TrussScene`."""

    def __init__(self, server: Any, frames: Frames, tension_scale: float = 2.0, speed: float = 1.0,
                 autoplay: bool = True) -> None:
        self.server = server
        self.frames = frames
        self.scene = TrussScene(server, frames.n_vertices, frames.topology, tension_scale, reference=frames.q[0])
        gui = server.gui
        n = len(frames.times)
        gui.add_markdown(f"**{Path(frames.source).name or frames.source}** — {n} frames, "
                         f"{frames.times[-1] - frames.times[0]:.2f} s, {frames.n_vertices // 4} modules, "
                         f"{len(frames.topology.tendon_pairs)} tendons"
                         + "".join(f"\n\n_{note}_" for note in frames.notes))
        self.play_button = gui.add_button("Pause" if autoplay else "Play")
        self.slider = gui.add_slider("frame", min=0, max=max(n - 1, 1), step=1, initial_value=0, disabled=n < 2)
        self.time_text = gui.add_text("time (s)", f"{frames.times[0]:.2f}", disabled=True)
        speed_label = min(SPEEDS, key=lambda s: abs(float(s) - speed))
        self.speed = gui.add_dropdown("speed", SPEEDS, initial_value=speed_label)
        self.loop = gui.add_checkbox("loop", True)
        self.playing = autoplay and n > 1
        self.sim_time = float(frames.times[0])
        self._shown = -1
        self._lock = threading.Lock()

        # viser's handler decorators are unannotated (they return their argument)
        @self.play_button.on_click  # type: ignore[untyped-decorator]
        def _(_event: Any) -> None:
            self.playing = not self.playing
            self.play_button.label = "Pause" if self.playing else "Play"

        @self.slider.on_update  # type: ignore[untyped-decorator]
        def _(_event: Any) -> None:
            k = int(self.slider.value)
            if k != self.frame_at(self.sim_time):  # moved by the user: continue from there
                self.sim_time = float(self.frames.times[k])
            self.show(k)

        self.show(0)

    def show(self, k: int) -> None:
        with self._lock:
            if k == self._shown:
                return
            self._shown = k
            f = self.frames
            self.scene.show(f.q[k], None if f.tensions is None else f.tensions[k])
            self.time_text.value = f"{f.times[k]:.2f}"

    def frame_at(self, t: float) -> int:
        """Index of the last frame at or before simulated time ``t``."""
        times = self.frames.times
        return int(np.clip(np.searchsorted(times, t + 1e-9, side="right") - 1, 0, len(times) - 1))

    def tick(self, wall_dt: float) -> None:
        """Advance playback by ``wall_dt`` wall seconds."""
        if not self.playing:
            return
        times = self.frames.times
        self.sim_time += wall_dt * float(self.speed.value)
        if self.sim_time > times[-1]:
            if self.loop.value:
                self.sim_time = float(times[0])
            else:
                self.sim_time = float(times[-1])
                self.playing = False
                self.play_button.label = "Play"
        k = self.frame_at(self.sim_time)
        if k != int(self.slider.value):
            self.slider.value = k
        self.show(k)


def run_loop(tick: Callable[[float], None], stop: threading.Event | None = None) -> None:
    """Call ``tick(wall_dt)`` every TICK_S until ``stop`` is set or Ctrl-C."""
    stop = stop or threading.Event()
    last = time.monotonic()
    try:
        while not stop.is_set():
            time.sleep(TICK_S)
            now = time.monotonic()
            tick(now - last)
            last = now
    except KeyboardInterrupt:
        pass


def serve_replay(frames: Frames, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, speed: float = 1.0,
                 tension_scale: float = 2.0, stop: threading.Event | None = None,
                 on_ready: Callable[[str], None] | None = None) -> None:
    """Serve the replay page until Ctrl-C / SIGTERM (``stop``)."""
    server = start_server(host, port, f"trussbot view: {Path(frames.source).name}")
    try:
        player = Player(server, frames, tension_scale=tension_scale, speed=speed)
        url = f"http://{'[' + host + ']' if ':' in host else host}:{port}"
        if on_ready is not None:
            on_ready(url)
        run_loop(player.tick, stop)
    finally:
        server.stop()


# ---------------------------------------------------------------------------------------------
# command line


def port_number(text: str) -> int:
    """argparse type: a TCP port 1..65535."""
    import argparse

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a port number 1..65535, got {text!r}") from None
    if not 1 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"must be a port number 1..65535, got {value}")
    return value


def positive_float(text: str) -> float:
    import argparse

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}") from None
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}")
    return value


def add_view_parser(subparsers: Any) -> Any:
    """Declare ``view`` on an argparse ``subparsers`` object; sets ``func=run_view``."""
    p = subparsers.add_parser("view", help="3D view in the browser: replay a trajectory or bag, or follow sim_node (--live)",
                              description="Serve a 3D view of the truss at http://HOST:PORT (default 127.0.0.1:8080).")
    p.add_argument("path", nargs="?", metavar="PATH",
                   help="trajectory.npz or its directory (trussbot simulate --out), or a rosbag2 directory/.mcap")
    p.add_argument("--live", action="store_true", help="follow a running sim_node instead (truss/vertices, tendon_state)")
    p.add_argument("--namespace", default="", metavar="NS",
                   help="ROS namespace of the robot, e.g. /robot1 (live topics, or the bag's topics); default: root")
    p.add_argument("--host", default=DEFAULT_HOST, help="address to serve on (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=port_number, default=DEFAULT_PORT, help="TCP port (default 8080)")
    p.add_argument("--config", default=None, metavar="CONFIG",
                   help="configuration for the tendon layout (name or YAML); default: from the recording")
    p.add_argument("--speed", type=positive_float, default=1.0, metavar="X", help="initial playback speed (default 1)")
    p.add_argument("--tension-scale", type=positive_float, default=2.0, metavar="N",
                   help="tendon tension drawn full red, N (default 2)")
    p.set_defaults(func=run_view)
    return p


def _error(message: str) -> int:
    from .simulate_cli import usage_error

    return usage_error("view", message)


def run_view(args: Any) -> int:
    """Run ``trussbot view`` for parsed ``args``; returns the exit code."""
    import signal
    import sys

    if args.live == bool(args.path):
        return _error("give a PATH to replay, or --live (not both)")
    stop = threading.Event()

    def on_signal(signum: int, _frame: Any) -> None:
        stop.set()

    previous = signal.signal(signal.SIGTERM, on_signal)

    def ready(url: str) -> None:
        print(f"trussbot view: open {url}  (Ctrl-C stops)", flush=True)
        if args.host not in ("127.0.0.1", "localhost", "::1"):
            sys.stderr.write(f"trussbot: warning: view: serving on {args.host}: reachable from other machines\n")

    try:
        if args.live:
            try:
                serve_live = load_plugin(VIEWER_SOURCES, "live", "--live (ROS 2, rclpy)")
            except PluginMissing as exc:
                return _error(str(exc))
            code: int = serve_live(namespace=args.namespace, host=args.host, port=args.port, config=args.config,
                                   tension_scale=args.tension_scale, stop=stop, on_ready=ready)
            return code
        frames = load_frames(args.path, config=args.config, namespace=args.namespace)
        for note in frames.notes:
            sys.stderr.write(f"trussbot: warning: view: {note}\n")
        serve_replay(frames, host=args.host, port=args.port, speed=args.speed, tension_scale=args.tension_scale,
                     stop=stop, on_ready=ready)
        return 0
    except ViewerError as exc:
        return _error(str(exc))
    finally:
        signal.signal(signal.SIGTERM, previous)
