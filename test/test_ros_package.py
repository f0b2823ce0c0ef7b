"""Packaging checks: the trussbot_msgs interfaces, ros2run-style resolution of the installed
executables, and a colcon build of the repository in a temporary workspace.

The colcon test takes ~20 s; skip it with TRUSSBOT_SKIP_COLCON=1 (or ``-m "not colcon"``).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "trussbot_ros"
EXECUTABLES = ("sim_node", "actuation_node", "gait_node", "hardware_bridge", "bag_recorder")
VENV_BIN = Path(sys.executable).parent

# Field contract of the interfaces (names and ROS IDL types, in declaration order).
MSG_FIELDS = {
    "TendonCommand": {"header": "std_msgs/Header", "names": "sequence<string>",
                      "lengths": "sequence<double>"},
    "TendonState": {"header": "std_msgs/Header", "names": "sequence<string>",
                    "max_lengths": "sequence<double>", "lengths": "sequence<double>",
                    "tensions": "sequence<double>"},
    "GaitStatus": {"header": "std_msgs/Header", "running": "boolean", "cycle": "uint32",
                   "phase": "uint32", "phases_per_cycle": "uint32",
                   "contracted": "sequence<string>"},
    "CommandStatus": {"header": "std_msgs/Header", "accepted": "boolean", "reason": "string",
                      "names": "sequence<string>"},
}


# --------------------------------------------------------------------------- (a) interfaces
@pytest.mark.parametrize("name", sorted(MSG_FIELDS))
def test_msg_fields(name: str) -> None:
    import trussbot_msgs.msg

    cls = getattr(trussbot_msgs.msg, name)
    fields = cls.get_fields_and_field_types()
    assert list(fields.items()) == list(MSG_FIELDS[name].items())


def _sample_messages() -> list:
    from std_msgs.msg import Header
    from trussbot_msgs.msg import CommandStatus, GaitStatus, TendonCommand, TendonState

    header = Header(frame_id="truss")
    header.stamp.sec, header.stamp.nanosec = 12, 345
    return [
        TendonCommand(header=header, names=["t0", "t1"], lengths=[0.105, 0.0625]),
        TendonState(header=header, names=["t0", "t1"], max_lengths=[0.105, 0.0625],
                    lengths=[0.101, 0.0625], tensions=[0.0, 3.25]),
        GaitStatus(header=header, running=True, cycle=3, phase=2, phases_per_cycle=6,
                   contracted=["t2", "t5"]),
        CommandStatus(header=header, accepted=False, reason="length out of range: t1",
                      names=["t1"]),
    ]


@pytest.mark.parametrize("index", range(4))
def test_msg_serialization_roundtrip(index: int) -> None:
    from rclpy.serialization import deserialize_message, serialize_message

    msg = _sample_messages()[index]
    data = serialize_message(msg)
    assert isinstance(data, bytes) and len(data) > 0
    back = deserialize_message(data, type(msg))
    assert back == msg  # compare decoded messages, never raw CDR bytes (padding is undefined)


def test_msg_package_in_ament_index() -> None:
    from ament_index_python import get_package_share_directory

    share = Path(get_package_share_directory("trussbot_msgs"))
    assert (share / "package.xml").is_file()
    assert (share / "msg" / "TendonCommand.msg").is_file()


# ------------------------------------------------------------------ (b) ros2run resolution
def _ros2run_executables(package: str) -> dict[str, Path]:
    """What `ros2 run <package> <exe>` can start: executable files in <prefix>/lib/<package>."""
    from ament_index_python import get_package_prefix

    libdir = Path(get_package_prefix(package)) / "lib" / package
    assert libdir.is_dir(), f"{libdir} missing (run scripts/setup.sh)"
    return {p.name: p for p in libdir.iterdir() if p.is_file() and os.access(p, os.X_OK)}


@pytest.mark.parametrize("exe", EXECUTABLES)
def test_executable_resolves_like_ros2run(exe: str) -> None:
    found = _ros2run_executables(PACKAGE)
    assert exe in found, f"{exe} not in {sorted(found)}"


def test_package_share_has_package_xml() -> None:
    from ament_index_python import get_package_share_directory

    assert (Path(get_package_share_directory(PACKAGE)) / "package.xml").is_file()


# ------------------------------------------------------------------------ (c) colcon build
_TOP_LEVEL_SKIP = {".git", ".venv", "build", "install", "log", "out", "msg",
                   ".pytest_cache", ".mypy_cache", ".ruff_cache"}
_ANYWHERE_SKIP = shutil.ignore_patterns("__pycache__", "*.egg-info", "*.pyc")


def _ignore(directory: str, names: list[str]) -> set[str]:
    skip = set(_ANYWHERE_SKIP(directory, names))
    if Path(directory).resolve() == REPO:
        skip |= _TOP_LEVEL_SKIP & set(names)
    return skip


@pytest.mark.colcon
@pytest.mark.skipif(os.environ.get("TRUSSBOT_SKIP_COLCON") == "1",
                    reason="TRUSSBOT_SKIP_COLCON=1")
def test_colcon_build_workspace(tmp_path: Path, ros_env: dict[str, str]) -> None:
    colcon = VENV_BIN / "colcon"
    assert colcon.is_file(), "colcon not in the venv: run scripts/setup.sh"

    # Workspace recipe of docs/ros-setup.md: colcon does not look for packages inside a
    # package, so msg/ gets its own entry in src/ (here a copy; a symlink works the same).
    src = tmp_path / "src"
    shutil.copytree(REPO, src / PACKAGE, ignore=_ignore, symlinks=True)
    shutil.copytree(REPO / "msg", src / "trussbot_msgs", ignore=shutil.ignore_patterns("build"))

    env = dict(ros_env)
    env["PATH"] = f"{VENV_BIN}{os.pathsep}{env.get('PATH', '')}"
    env["VIRTUAL_ENV"] = sys.prefix
    env["COLCON_HOME"] = str(tmp_path / "colcon_home")
    env.pop("COLCON_PREFIX_PATH", None)
    cmd = [str(colcon), "--log-base", "log", "build", "--base-paths", "src",
           "--build-base", "build", "--install-base", "install",
           "--event-handlers", "console_direct-", "console_cohesion+", "desktop_notification-",
           "--cmake-args", "-DBUILD_TESTING=OFF", f"-DPython3_EXECUTABLE={sys.executable}"]
    proc = subprocess.run(cmd, check=False, cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=900, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, (
        f"colcon build failed ({proc.returncode}):\n{proc.stdout[-6000:]}\n{proc.stderr[-6000:]}")

    install = tmp_path / "install"
    for exe in EXECUTABLES:
        path = install / PACKAGE / "lib" / PACKAGE / exe
        assert path.is_file() and os.access(path, os.X_OK), f"{path} missing or not executable"
    assert (install / PACKAGE / "share/ament_index/resource_index/packages" / PACKAGE).is_file()
    msg_modules = list(install.glob("trussbot_msgs/lib/python3*/site-packages/trussbot_msgs/msg"))
    assert msg_modules and (msg_modules[0] / "_tendon_command.py").is_file(), msg_modules

    # Used as a ROS user would: source the workspace, then resolve and import from it.
    check = textwrap.dedent(f"""
        from pathlib import Path
        from ament_index_python import get_package_prefix
        from rclpy.serialization import deserialize_message, serialize_message
        import trussbot_msgs
        from trussbot_msgs.msg import TendonCommand
        install = Path({str(install)!r})
        assert Path(trussbot_msgs.__file__).is_relative_to(install), trussbot_msgs.__file__
        assert Path(get_package_prefix("{PACKAGE}")) == install / "{PACKAGE}"
        m = TendonCommand(names=["t0"], lengths=[0.1])
        assert deserialize_message(serialize_message(m), TendonCommand) == m
        print("ok")
    """)
    script = f'source "{install}/setup.bash" && exec python -c "$1"'
    proc = subprocess.run(["bash", "-c", script, "bash", check], check=False, cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=120,
                          stdin=subprocess.DEVNULL)
    assert proc.returncode == 0 and proc.stdout.strip().endswith("ok"), proc.stdout + proc.stderr
