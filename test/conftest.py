"""Shared pytest setup: keep every ROS 2 participant of a test run on this machine and on a
ROS_DOMAIN_ID no other concurrently running test process uses.

Runs at import time (before any test module can call rclpy.init), so everything a test
starts -- in-process nodes and node subprocesses alike -- inherits:
  * the DDS variables of TRUSSBOT_DDS (trussbot_ros/dds_env.py; default ``loopback``: the Fast
    DDS profile config/dds_localhost.xml and ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT, so
    every DDS socket is bound to 127.0.0.1; OFF is kept if the caller chose it),
  * ROS_STATIC_PEERS removed,
  * ROS_DOMAIN_ID = a free id in 1..101, held through a lock file for the process lifetime
    (override with TRUSSBOT_ROS_DOMAIN_ID=<id>).
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import pytest

from trussbot_ros import dds_env

# 0..101 are valid with the default DDS port mapping on Linux; 0 (the default) is left to
# whatever else runs on the machine.
_DOMAIN_IDS = range(1, 102)
_domain_lock: IO[str] | None = None


def _claim_domain_id() -> int:
    """Return a ROS_DOMAIN_ID no other live process of this machine has claimed here."""
    global _domain_lock
    lock_dir = Path(tempfile.gettempdir()) / "trussbot-ros-domains"
    lock_dir.mkdir(exist_ok=True)
    start = os.getpid() % len(_DOMAIN_IDS)
    for k in range(len(_DOMAIN_IDS)):
        domain = _DOMAIN_IDS[(start + k) % len(_DOMAIN_IDS)]
        f = open(lock_dir / f"{domain}.lock", "w")  # noqa: SIM115 (held open while the process runs)
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        _domain_lock = f  # released by the OS when this process exits
        return domain
    raise RuntimeError(f"no free ROS_DOMAIN_ID in {lock_dir}")


def _configure_ros_env() -> int:
    dds_env.apply(os.environ)
    explicit = os.environ.get("TRUSSBOT_ROS_DOMAIN_ID")
    domain = int(explicit) if explicit else _claim_domain_id()
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    return domain


ROS_DOMAIN_ID = _configure_ros_env()


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "colcon: builds the repository with colcon (~20 s); TRUSSBOT_SKIP_COLCON=1 skips")


def pytest_report_header(config: pytest.Config) -> str:
    return (f"ROS_DOMAIN_ID={ROS_DOMAIN_ID} "
            f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']} "
            f"{dds_env.PROFILE_VAR}={os.environ.get(dds_env.PROFILE_VAR, '(none)')}")


@pytest.fixture(scope="session")
def ros_domain_id() -> int:
    """The ROS_DOMAIN_ID of this test process (already exported in os.environ)."""
    return ROS_DOMAIN_ID


@pytest.fixture
def ros_env() -> dict[str, str]:
    """A copy of os.environ for ROS subprocesses: same domain, same DDS profile (loopback)."""
    return dict(os.environ)


@pytest.fixture
def rclpy_context() -> Iterator[Any]:
    """A fresh, initialised rclpy Context for one test, shut down afterwards.

    Use with explicit ``context=``: ``rclpy.create_node(name, context=ctx)`` and
    ``SingleThreadedExecutor(context=ctx)``.
    """
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        if ctx.ok():
            rclpy.shutdown(context=ctx)
