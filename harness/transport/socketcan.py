"""The ``socketcan:<interface>`` transport: Linux SocketCAN on a (virtual) CAN interface.

``auto`` takes the first up *virtual* CAN interface (vcan/vxcan, never a real
controller that could be wired to a vehicle) when the kernel lets us open
``AF_CAN`` raw sockets. The receive buffer is enlarged (32 MiB asked for).
"""

from __future__ import annotations

import os
import socket
from pathlib import Path
from typing import Any

import can

from steer_sil.harness.transport.io import enlarge_rcvbuf
from steer_sil.harness.transport.spec import (
    BusSpec,
    BusSpecError,
    BusUnavailableError,
    Capabilities,
)

__all__ = ["SOCKETCAN", "SocketCanTransport", "detect_vcan"]

_ARPHRD_CAN = 280
_IFF_UP = 0x1
_IFNAMSIZ = 16
_SYSFS_NET = Path("/sys/class/net")


def detect_vcan(sysfs_net: Path = _SYSFS_NET) -> str | None:
    """Return the first up virtual CAN interface usable through SocketCAN, if any.

    An interface qualifies when its ARP hardware type is 280 (``ARPHRD_CAN``), its
    ``IFF_UP`` flag is set and it is a virtual device (its sysfs node is under
    ``/sys/devices/virtual``: vcan/vxcan, never a real CAN controller that could be
    wired to a vehicle), and the kernel lets us open an ``AF_CAN`` raw socket.

    Parameters
    ----------
    sysfs_net
        Directory with one entry per network interface.

    Returns
    -------
    str or None
        Interface name (e.g. ``"vcan0"``), or ``None`` if there is none.
    """
    try:
        entries = sorted(sysfs_net.iterdir())
    except OSError:
        return None
    candidates: list[str] = []
    for entry in entries:
        try:
            if_type = int((entry / "type").read_text().strip())
            flags = int((entry / "flags").read_text().strip(), 16)
        except (OSError, ValueError):
            continue
        if if_type != _ARPHRD_CAN or not flags & _IFF_UP:
            continue
        if "/devices/virtual/" not in os.path.realpath(entry):
            continue
        candidates.append(entry.name)
    if not candidates or not _socketcan_usable():
        return None
    return candidates[0]


def _socketcan_usable() -> bool:
    """Whether this kernel lets us open a raw CAN socket."""
    af_can = getattr(socket, "AF_CAN", None)
    can_raw = getattr(socket, "CAN_RAW", None)
    if af_can is None or can_raw is None:
        return False
    try:
        socket.socket(af_can, socket.SOCK_RAW, can_raw).close()
    except OSError:
        return False
    return True


class SocketCanTransport:
    """``socketcan:<interface>`` (see the module docstring)."""

    name = "socketcan"
    form = "socketcan:<interface>"
    help = "'socketcan:<interface>' (e.g. socketcan:vcan0)"
    capabilities = Capabilities(
        own_echo=True, kernel_timestamps=True, fd=True, in_process=False,
        timestamps="SO_TIMESTAMPNS receive time stamps of the recorder's SocketCAN socket "
                   "(software stamps taken by the kernel at receive; python-can asks for no "
                   "hardware stamps)",
    )

    def parse(self, spec: str, rest: str | None) -> BusSpec:
        """``socketcan:<interface>``: a network interface name."""
        if not rest:
            raise BusSpecError("socketcan needs an interface name")
        if len(rest) >= _IFNAMSIZ or any(c in rest for c in "/: \t") or rest in (".", ".."):
            raise BusSpecError(f"{rest!r} is not a network interface name")
        return BusSpec("socketcan", rest)

    def auto(self) -> BusSpec | None:
        """The first up virtual CAN interface (:func:`detect_vcan`), if any."""
        vcan = detect_vcan()
        return None if vcan is None else BusSpec("socketcan", vcan)

    def check(self, spec: BusSpec, *, sysfs_net: Path = _SYSFS_NET, **options: Any) -> None:
        """A kernel with SocketCAN and the interface present and up."""
        if not _socketcan_usable():
            raise BusUnavailableError(
                f"bus {spec}: this kernel has no SocketCAN (no AF_CAN raw sockets); expected "
                "a Linux kernel with the can, can_raw and vcan modules ('modprobe vcan'), or "
                "use --bus udp_multicast"
            )
        node = sysfs_net / spec.channel
        if not node.exists():
            raise BusUnavailableError(
                f"bus {spec}: no network interface {spec.channel!r}; create it with "
                f"'ip link add dev {spec.channel} type vcan && ip link set up {spec.channel}'"
            )
        try:
            flags = int((node / "flags").read_text().strip(), 16)
        except (OSError, ValueError):
            flags = _IFF_UP
        if not flags & _IFF_UP:
            raise BusUnavailableError(
                f"bus {spec}: interface {spec.channel!r} is down; bring it up with "
                f"'ip link set up {spec.channel}'"
            )

    def open(self, spec: BusSpec, *, receive_own_messages: bool, rcvbuf_bytes: int,
             batch: bool) -> can.BusABC:
        """python-can's socketcan bus with an enlarged receive buffer."""
        # fd: the lockstep markers are CAN FD frames (a vcan interface carries them)
        bus = can.Bus(interface="socketcan", channel=spec.channel,
                      receive_own_messages=receive_own_messages, fd=True)
        # A raw CAN socket drops frames just like UDP once its (default ~200 KiB,
        # ~280 frames) receive queue is full; measured on vcan0 with a 1000-frame burst.
        sock = getattr(bus, "socket", None)
        if isinstance(sock, socket.socket):
            try:
                enlarge_rcvbuf(sock, rcvbuf_bytes)
            except BaseException:
                bus.shutdown()
                raise
        return bus

    def private(self, spec: BusSpec, port: int) -> BusSpec | None:
        """None: an interface is what it is."""
        return None

    def variant(self, spec: BusSpec, tag: str) -> BusSpec | None:
        """None: the runs are processes on the interface."""
        return None

    def shared(self, spec: BusSpec) -> bool:
        """True: every run on the interface hears every other."""
        return True

    def log_channel(self, spec: BusSpec) -> str | None:
        """The interface name."""
        return spec.channel


SOCKETCAN = SocketCanTransport()
