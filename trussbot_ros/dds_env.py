"""Where the DDS traffic of the project's ROS processes may go: the environment that decides it.

``TRUSSBOT_DDS`` chooses (default ``loopback``):

``loopback``
    ``FASTRTPS_DEFAULT_PROFILES_FILE`` = ``config/dds_localhost.xml`` (or ``TRUSSBOT_DDS_PROFILE``)
    and ``ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT``: Fast DDS uses shared memory and UDP on
    127.0.0.1 only; every socket of the process is bound to 127.0.0.1, discovery is unicast to
    127.0.0.1. Only processes on this machine can reach it. (SYSTEM_DEFAULT, not LOCALHOST: with
    LOCALHOST rmw_fastrtps adds a UDP transport of its own, without an interface list, to any
    profile, whose send sockets bind 0.0.0.0 and the address of every network interface.)
    ``OFF``, if already set, is kept (in-process only: no discovery at all).
``localhost``
    ROS 2's ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` without a profile: participants on
    other machines are not discovered, but the sockets listen on every interface (0.0.0.0) and
    the announced locators include the interface addresses.
``lan``
    ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` without a profile: multicast discovery on the local
    network; nodes on other machines of the network see and reach these ones.

Every mode removes ``ROS_STATIC_PEERS``. ``ROS_DOMAIN_ID`` is left to the caller.

Fast DDS falls back to its defaults (multicast, every interface) when it cannot load a profile,
and with SYSTEM_DEFAULT nothing else would hold it back. So before mode ``loopback`` hands a
profile out, :func:`verify_profile` loads it once in a child process with discovery ``OFF``
(which sends nothing, whatever the profile) and checks that Fast DDS reported no XML error and
that the child's sockets are all on 127.0.0.1; the result is remembered per profile content in
``<venv>/.trussbot-setup/`` (~1 s the first time).

    python -m trussbot_ros.dds_env          # prints the export/unset lines (scripts/env.sh evals them)

No rclpy import: usable before rclpy is loaded (test/conftest.py, main_job, the viewer).
"""

from __future__ import annotations

import hashlib
import os
import re
import shlex
import subprocess
import sys
import xml.etree.ElementTree as ET
from collections.abc import Mapping, MutableMapping
from pathlib import Path

MODES = ("loopback", "localhost", "lan")
DEFAULT_MODE = "loopback"
PROFILE_NAME = "dds_localhost.xml"
PROFILE_VAR = "FASTRTPS_DEFAULT_PROFILES_FILE"
RANGE_VAR = "ROS_AUTOMATIC_DISCOVERY_RANGE"
#: ROS_DOMAIN_ID of the profile check when the caller has none: the highest valid id, which the
#: project's runs (1..101) and ROS 2's default (0) leave alone.
CHECK_DOMAIN_ID = 232
#: Variables this module sets or removes.
MANAGED = (PROFILE_VAR, RANGE_VAR, "ROS_STATIC_PEERS")


class DdsConfigError(ValueError):
    """TRUSSBOT_DDS / TRUSSBOT_DDS_PROFILE / RMW_IMPLEMENTATION cannot give what was asked."""


def default_profile() -> Path:
    """``config/dds_localhost.xml`` of the source tree, else the installed share/trussbot_ros copy."""
    candidates = [Path(__file__).resolve().parent.parent / "config" / PROFILE_NAME]
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    candidates += [Path(p) / "share" / "trussbot_ros" / "config" / PROFILE_NAME for p in [*prefixes, sys.prefix]]
    for path in candidates:
        if path.is_file():
            return path
    return candidates[0]


def check_profile(path: Path) -> None:
    """Raise DdsConfigError unless ``path`` is a readable XML file with a default participant
    profile. (Fast DDS falls back to its defaults -- multicast on every interface -- when it
    cannot parse the file, so a broken profile must stop the run instead.)"""
    try:
        root = ET.parse(path).getroot()
    except FileNotFoundError:
        raise DdsConfigError(f"DDS profile {path}: no such file") from None
    except (OSError, ET.ParseError) as exc:
        raise DdsConfigError(f"DDS profile {path}: not readable XML ({exc})") from None
    participants = [el for el in root.iter() if el.tag.rsplit("}", 1)[-1] == "participant"]
    if not any(el.get("is_default_profile") == "true" for el in participants):
        raise DdsConfigError(f"DDS profile {path}: no <participant is_default_profile=\"true\">")


_CHECK_CHILD = """
import os
import rclpy
from trussbot_ros.proc_sockets import bound_sockets
rclpy.init()
node = rclpy.create_node("trussbot_dds_profile_check")
for s in bound_sockets(os.getpid()):
    print("socket", s, "loopback" if s.loopback else "OTHER")
node.destroy_node()
rclpy.shutdown()
"""
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def _stamp(path: Path) -> Path:
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    return Path(sys.prefix) / ".trussbot-setup" / f"dds-profile-{digest}.ok"


def verify_profile(path: Path, env: Mapping[str, str] | None = None, timeout: float = 60.0) -> None:
    """Raise DdsConfigError unless Fast DDS loads ``path`` without error and then binds only
    loopback (see the module docstring). Cached per content of ``path``."""
    check_profile(path)
    stamp = _stamp(path)
    if stamp.exists():
        return
    child_env = {k: v for k, v in (os.environ if env is None else env).items() if k not in MANAGED}
    # the caller's domain, else CHECK_DOMAIN_ID (no other participant; OFF sends nothing anyway)
    child_env.update({PROFILE_VAR: str(path), RANGE_VAR: "OFF",
                      "ROS_DOMAIN_ID": child_env.get("ROS_DOMAIN_ID") or str(CHECK_DOMAIN_ID)})
    try:
        r = subprocess.run([sys.executable, "-c", _CHECK_CHILD], env=child_env, capture_output=True,
                           text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise DdsConfigError(f"DDS profile {path}: check did not finish in {timeout:.0f} s") from None
    errors = [_ANSI.sub("", line).strip() for line in (r.stdout + r.stderr).splitlines() if "Error" in line]
    if r.returncode != 0 or errors:
        detail = errors[0] if errors else (r.stderr.strip().splitlines() or ["no output"])[-1]
        raise DdsConfigError(f"DDS profile {path}: Fast DDS does not load it: {detail}")
    # lines "socket <proto> <address:port> loopback|OTHER"
    sockets = [line.split()[1:] for line in r.stdout.splitlines() if line.startswith("socket ")]
    others = [" ".join(s[:-1]) for s in sockets if s[-1] == "OTHER"]
    if not sockets:
        raise DdsConfigError(f"DDS profile {path}: check saw no DDS socket at all")
    if others:
        raise DdsConfigError(f"DDS profile {path}: Fast DDS still binds beyond loopback: {', '.join(others)}")
    try:
        stamp.parent.mkdir(parents=True, exist_ok=True)
        stamp.write_text(r.stdout)
    except OSError:
        pass  # read-only prefix: check again next time


def dds_environment(base: Mapping[str, str] | None = None, *, verify: bool = True) -> dict[str, str]:
    """``base`` (default os.environ) with the DDS variables of its ``TRUSSBOT_DDS`` mode.
    ``verify``: in mode loopback, load the profile once with Fast DDS (:func:`verify_profile`)."""
    env = dict(os.environ if base is None else base)
    mode = env.get("TRUSSBOT_DDS", "") or DEFAULT_MODE
    if mode not in MODES:
        raise DdsConfigError(f"TRUSSBOT_DDS={mode!r}: allowed {' | '.join(MODES)}")
    env.pop("ROS_STATIC_PEERS", None)
    ours = env.get("TRUSSBOT_DDS_PROFILE") or str(default_profile())
    if mode == "loopback":
        rmw = env.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") or "rmw_fastrtps_cpp"
        if rmw not in ("rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp"):
            raise DdsConfigError(f"TRUSSBOT_DDS=loopback needs Fast DDS, RMW_IMPLEMENTATION is {rmw}; "
                                 "unset it or choose TRUSSBOT_DDS=localhost|lan")
        if verify:
            verify_profile(Path(ours), env)
        else:
            check_profile(Path(ours))
        env[PROFILE_VAR] = ours
        if env.get(RANGE_VAR) != "OFF":
            env[RANGE_VAR] = "SYSTEM_DEFAULT"
        return env
    if env.get(PROFILE_VAR) in (ours, str(default_profile())):
        del env[PROFILE_VAR]  # the loopback profile belongs to mode loopback only
    if mode == "localhost":
        if env.get(RANGE_VAR) != "OFF":
            env[RANGE_VAR] = "LOCALHOST"
    else:
        env[RANGE_VAR] = "SUBNET"
    return env


def apply(environ: MutableMapping[str, str] | None = None, *, verify: bool = True) -> dict[str, str]:
    """Set ``environ`` (default os.environ) to its mode's DDS variables, in place; returns them."""
    target = os.environ if environ is None else environ
    new = dds_environment(target, verify=verify)
    for key in MANAGED:
        if key in new:
            target[key] = new[key]
        else:
            target.pop(key, None)
    return {k: new[k] for k in MANAGED if k in new}


def shell_lines(env: Mapping[str, str]) -> list[str]:
    """``export``/``unset`` lines that give a POSIX shell the managed variables of ``env``."""
    return [f"export {k}={shlex.quote(env[k])}" if k in env else f"unset {k}" for k in MANAGED]


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if args:
        print("usage: python -m trussbot_ros.dds_env   (prints export/unset lines for TRUSSBOT_DDS="
              f"{'|'.join(MODES)})", file=sys.stderr)
        return 0 if args[0] in ("-h", "--help") else 2
    try:
        env = dds_environment()
    except DdsConfigError as exc:
        print(f"trussbot: error: {exc}", file=sys.stderr)
        return 2
    print("\n".join(shell_lines(env)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
