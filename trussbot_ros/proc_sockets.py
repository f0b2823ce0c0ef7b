"""The UDP and TCP sockets a process holds, read from /proc (no ``ss`` needed).

``/proc/<pid>/fd`` names each open socket by inode (``socket:[12345]``);
``/proc/<pid>/net/{udp,udp6,tcp,tcp6}`` list the sockets of the process's network namespace
with their inode and local address. Joining the two gives the bound address of every UDP and
TCP socket of that one process.

    python -m trussbot_ros.proc_sockets PID [PID ...]    # one line per socket
"""

from __future__ import annotations

import contextlib
import ipaddress
import os
import socket
import struct
import sys
from dataclasses import dataclass
from pathlib import Path

PROTOCOLS = ("udp", "udp6", "tcp", "tcp6")
#: TCP state 0A: the socket listens.
TCP_LISTEN = "0A"


@dataclass(frozen=True)
class BoundSocket:
    proto: str  # udp | udp6 | tcp | tcp6
    address: str  # local address, e.g. 127.0.0.1, 0.0.0.0, ::, 192.0.2.2
    port: int
    state: str  # hex TCP state (0A = LISTEN); 07 for UDP
    inode: int

    @property
    def loopback(self) -> bool:
        """Bound to a loopback address (127.0.0.0/8, ::1, ::ffff:127.x.y.z) only."""
        ip = ipaddress.ip_address(self.address)
        if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
            ip = ip.ipv4_mapped
        return ip.is_loopback

    def __str__(self) -> str:
        host = f"[{self.address}]" if ":" in self.address else self.address
        listen = " LISTEN" if self.proto.startswith("tcp") and self.state == TCP_LISTEN else ""
        return f"{self.proto} {host}:{self.port}{listen}"


def _decode_address(hex_address: str) -> tuple[str, int]:
    """``0100007F:1F90`` -> ('127.0.0.1', 8080); IPv6 addresses are four native-endian words."""
    host, port = hex_address.split(":")
    raw = bytes.fromhex(host)
    if len(raw) == 4:
        return socket.inet_ntop(socket.AF_INET, struct.pack("=I", struct.unpack(">I", raw)[0])), int(port, 16)
    words = struct.unpack(">4I", raw)
    return socket.inet_ntop(socket.AF_INET6, struct.pack("=4I", *words)), int(port, 16)


def socket_inodes(pid: int) -> set[int]:
    """Inodes of the sockets among the open file descriptors of ``pid``."""
    inodes: set[int] = set()
    fd_dir = Path(f"/proc/{pid}/fd")
    for fd in fd_dir.iterdir():
        try:
            target = os.readlink(fd)
        except OSError:  # closed meanwhile
            continue
        if target.startswith("socket:["):
            inodes.add(int(target[8:-1]))
    return inodes


def bound_sockets(pid: int) -> list[BoundSocket]:
    """Every UDP/TCP socket (IPv4 and IPv6) that process ``pid`` holds, sorted."""
    inodes = socket_inodes(pid)
    found: list[BoundSocket] = []
    for proto in PROTOCOLS:
        table = Path(f"/proc/{pid}/net/{proto}")
        if not table.exists():  # no IPv6 in this kernel
            continue
        for line in table.read_text().splitlines()[1:]:
            fields = line.split()
            inode = int(fields[9])
            if inode in inodes:
                address, port = _decode_address(fields[1])
                found.append(BoundSocket(proto, address, port, fields[3], inode))
    return sorted(found, key=lambda s: (s.proto, s.address, s.port))


def _descendants(pid: int) -> list[int]:
    found = [pid]
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            children = (task / "children").read_text().split()
        except OSError:
            continue
        for child in children:
            found += _descendants(int(child))
    return found


def process_tree_sockets(pid: int) -> list[BoundSocket]:
    """The sockets of ``pid`` and of all its descendants (processes gone meanwhile are skipped)."""
    out: list[BoundSocket] = []
    for p in _descendants(pid):
        with contextlib.suppress(OSError):
            out += bound_sockets(p)
    return out


def non_loopback(sockets: list[BoundSocket]) -> list[BoundSocket]:
    """The sockets bound to anything but loopback (0.0.0.0, ::, an interface address)."""
    return [s for s in sockets if not s.loopback]


def main(argv: list[str]) -> int:
    if not argv:
        print("usage: python -m trussbot_ros.proc_sockets PID [PID ...]", file=sys.stderr)
        return 2
    for pid in argv:
        for s in bound_sockets(int(pid)):
            print(f"{pid} {s}{'' if s.loopback else '   <-- not loopback'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
