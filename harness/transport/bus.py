"""Bus transports: the one place that builds a python-can bus.

Every other component takes a :class:`can.BusABC` instance; the CLI and the process
launchers turn a ``--bus SPEC`` string into a bus with :func:`open_bus`.

Accepted specs (see :data:`ACCEPTED_FORMS`):

``socketcan:<interface>``
    Linux SocketCAN on a (virtual) CAN interface, e.g. ``socketcan:vcan0``.
``udp_multicast[:<group>[:<port>]]``
    python-can's UDP multicast bus, **host-local**: the multicast TTL / hop limit is
    always 0, so no datagram leaves this host. IPv4 groups must be in 224.0.0.0/4
    (default ``239.74.163.2``, python-can's ``DEFAULT_GROUP_IPv4``), IPv6 groups in
    ff00::/8 and written in brackets, e.g. ``udp_multicast:[ff15::1]:43113``.
``virtual[:<channel>]``
    python-can's in-process bus (both ends must live in the same process).
``auto`` (or no spec)
    ``socketcan:<vcan>`` if an up virtual CAN interface exists and the kernel offers
    ``AF_CAN``, otherwise ``udp_multicast``.

Examples
--------
>>> parse_bus_spec("udp_multicast:239.1.2.3:5000")
BusSpec(interface='udp_multicast', channel='239.1.2.3', port=5000, hop_limit=0)
>>> str(parse_bus_spec("virtual"))
'virtual:steer-sil'
"""

from __future__ import annotations

import argparse
import collections
import ctypes
import errno
import ipaddress
import math
import os
import select
import socket
import struct
import sys
import time
import weakref
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Protocol

import can
import can.interfaces.virtual
import msgpack
from can.interfaces.udp_multicast import UdpMulticastBus
from can.interfaces.udp_multicast.utils import pack_message

__all__ = [
    "ACCEPTED_FORMS",
    "DEFAULT_UDP_GROUP",
    "DEFAULT_UDP_PORT",
    "DEFAULT_VIRTUAL_CHANNEL",
    "BusSpec",
    "BusSpecError",
    "BusUnavailableError",
    "HostLocalUdpMulticastBus",
    "IdleCores",
    "SendPath",
    "TransportError",
    "TransportFaults",
    "Waiter",
    "add_bus_argument",
    "check_bus",
    "detect_vcan",
    "multicast_hop_limit",
    "open_bus",
    "open_buses",
    "parse_bus_spec",
    "receive_buffer_bytes",
    "recv_ready",
    "send_frames",
]

Interface = Literal["socketcan", "udp_multicast", "virtual"]

#: python-can's ``UdpMulticastBus.DEFAULT_GROUP_IPv4`` (administratively scoped).
DEFAULT_UDP_GROUP = "239.74.163.2"
#: python-can's default UDP port of the multicast bus.
DEFAULT_UDP_PORT = 43113
#: Channel name of ``virtual`` without an explicit channel.
DEFAULT_VIRTUAL_CHANNEL = "steer-sil"
#: The spec forms, as listed in error messages and ``--bus`` help.
ACCEPTED_FORMS = (
    "socketcan:<interface>, udp_multicast[:<group>[:<port>]], virtual[:<channel>], auto"
)

_ARPHRD_CAN = 280
_IFF_UP = 0x1
_IFNAMSIZ = 16
_SYSFS_NET = Path("/sys/class/net")
#: Linux ``SO_RCVBUFFORCE`` (asm-generic/socket.h); Python's socket module lacks it.
_SO_RCVBUFFORCE = 33


class TransportError(Exception):
    """Base class of the transport errors."""


class BusSpecError(TransportError, ValueError):
    """A ``--bus`` spec that cannot be parsed or is not allowed."""


class BusUnavailableError(TransportError, OSError):
    """The bus of a valid spec cannot be used on this machine (the message says how to fix it)."""


@dataclass(frozen=True, slots=True)
class BusSpec:
    """A parsed bus spec.

    Parameters
    ----------
    interface
        python-can interface name: ``"socketcan"``, ``"udp_multicast"`` or ``"virtual"``.
    channel
        Network interface name (socketcan), multicast group address (udp_multicast)
        or in-process channel name (virtual).
    port
        UDP port for udp_multicast, ``None`` otherwise.
    hop_limit
        Multicast TTL / hop limit, hops. Must be 0: :func:`open_bus` refuses anything
        else because nothing may leave the host.
    """

    interface: Interface
    channel: str
    port: int | None = None
    hop_limit: int = 0

    def __str__(self) -> str:
        """Canonical spec string, parseable by :func:`parse_bus_spec`."""
        if self.interface == "udp_multicast":
            group = f"[{self.channel}]" if ":" in self.channel else self.channel
            port = DEFAULT_UDP_PORT if self.port is None else self.port
            return f"udp_multicast:{group}:{port}"
        return f"{self.interface}:{self.channel}"


def _spec_error(spec: str, reason: str) -> BusSpecError:
    return BusSpecError(f"invalid bus spec {spec!r}: {reason}; accepted forms: {ACCEPTED_FORMS}")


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


def _parse_port(spec: str, text: str) -> int:
    if not text.isdigit() or not 1 <= int(text) <= 65535:
        raise _spec_error(spec, f"port {text!r} is not an integer in 1..65535")
    return int(text)


def _parse_udp(spec: str, rest: str | None) -> BusSpec:
    if rest is None:
        return BusSpec("udp_multicast", DEFAULT_UDP_GROUP, DEFAULT_UDP_PORT)
    port_text: str | None = None
    if rest.startswith("["):
        group_text, sep, tail = rest[1:].partition("]")
        if not sep:
            raise _spec_error(spec, "IPv6 group has no closing ']'")
        if tail:
            if not tail.startswith(":"):
                raise _spec_error(spec, f"expected ':<port>' after the IPv6 group, got {tail!r}")
            port_text = tail[1:]
        expected_version = 6
    else:
        group_text, sep, tail = rest.partition(":")
        if sep:
            port_text = tail
        expected_version = 4
    try:
        group = ipaddress.ip_address(group_text)
    except ValueError:
        raise _spec_error(
            spec, f"group {group_text!r} is not an IP address (IPv6 must be in brackets)"
        ) from None
    if group.version != expected_version:
        raise _spec_error(spec, f"IPv6 group {group_text!r} must be written in brackets")
    if not group.is_multicast:
        raise _spec_error(
            spec,
            f"group {group_text} is not a multicast address "
            "(expected IPv4 in 224.0.0.0/4 or IPv6 in ff00::/8)",
        )
    port = DEFAULT_UDP_PORT if port_text is None else _parse_port(spec, port_text)
    return BusSpec("udp_multicast", str(group), port)


def parse_bus_spec(spec: str | None) -> BusSpec:
    """Parse a ``--bus`` spec.

    Parameters
    ----------
    spec
        One of ``socketcan:<interface>``, ``udp_multicast[:<group>[:<port>]]``,
        ``virtual[:<channel>]``, ``auto``; ``None`` or ``""`` mean ``auto``.

    Returns
    -------
    BusSpec
        The parsed spec; ``auto`` is resolved with :func:`detect_vcan`.

    Raises
    ------
    BusSpecError
        If the spec has none of the accepted forms.

    Examples
    --------
    >>> parse_bus_spec("socketcan:vcan0")
    BusSpec(interface='socketcan', channel='vcan0', port=None, hop_limit=0)
    >>> parse_bus_spec("udp_multicast")
    BusSpec(interface='udp_multicast', channel='239.74.163.2', port=43113, hop_limit=0)
    """
    text = "" if spec is None else spec.strip()
    if text in ("", "auto"):
        vcan = detect_vcan()
        if vcan is not None:
            return BusSpec("socketcan", vcan)
        return BusSpec("udp_multicast", DEFAULT_UDP_GROUP, DEFAULT_UDP_PORT)
    kind, sep, rest_text = text.partition(":")
    rest = rest_text if sep else None
    if kind == "socketcan":
        if not rest:
            raise _spec_error(text, "socketcan needs an interface name")
        if len(rest) >= _IFNAMSIZ or any(c in rest for c in "/: \t") or rest in (".", ".."):
            raise _spec_error(text, f"{rest!r} is not a network interface name")
        return BusSpec("socketcan", rest)
    if kind == "udp_multicast":
        return _parse_udp(text, rest)
    if kind == "virtual":
        if rest == "":
            raise _spec_error(text, "empty virtual channel name")
        return BusSpec("virtual", DEFAULT_VIRTUAL_CHANNEL if rest is None else rest)
    raise _spec_error(text, f"unknown interface {kind!r}")


_SO_ATTACH_FILTER = 26
_SO_TIMESTAMPNS = 35
_TIMESPEC = struct.Struct("@ll")
_MAX_BATCH = 64
"""Most frames packed into one datagram by :meth:`HostLocalUdpMulticastBus.send_batch`."""


def _own_port_filter(port: int) -> tuple[bytes, Any]:
    """A classic BPF socket filter that drops UDP datagrams from source ``port``.

    A UDP socket's filter sees the datagram from its UDP header on, so the
    source port is the half-word at offset 0. Returns the ``sock_fprog`` and
    the instruction buffer (which must stay alive while the filter is attached).
    """
    insns = [
        (0x28, 0, 0, 0),  # ldh [0]            A = UDP source port
        (0x15, 0, 1, port),  # jeq #port       own datagram -> drop
        (0x06, 0, 0, 0),  # ret #0             drop
        (0x06, 0, 0, 0x40000),  # ret #262144  keep (whole datagram)
    ]
    code = ctypes.create_string_buffer(b"".join(struct.pack("HBBI", *i) for i in insns))
    return struct.pack("HL", len(insns), ctypes.addressof(code)), code


def _message(d: dict[str, Any], timestamp: float) -> can.Message:
    d["timestamp"] = timestamp
    return can.Message(check=False, **d)


class HostLocalUdpMulticastBus(UdpMulticastBus):
    """python-can's UDP multicast bus, host-local, with python-can's echo semantics.

    python-can's :class:`~can.interfaces.udp_multicast.UdpMulticastBus` sends and
    receives on one socket bound to the group port, and because multicast loopback
    must stay on for other local processes to hear us, that socket also receives
    every frame it sent itself, whatever ``receive_own_messages`` says. This subclass
    sends from a second socket bound to its own ephemeral port and recognises its own
    datagrams by that source port (ports are unique per host): unless
    ``receive_own_messages`` is true they are dropped in the kernel by a socket
    filter (Linux; in Python elsewhere), else they are marked ``is_rx=False`` like
    SocketCAN.

    The datagram format is python-can's (one msgpack map per frame), so plain
    python-can ``udp_multicast`` peers interoperate. With ``batch=True``,
    :meth:`send_batch` packs up to 64 frames into one datagram (a msgpack array of
    those maps): far fewer system calls and wake-ups per tick, but only peers built
    on this class can read them; ``steer-sil run`` enables it only on the private
    port of a run whose nodes are all its own. Receiving accepts both forms always.

    Receiving reads the kernel's receive time stamp (``SO_TIMESTAMPNS``, seconds
    since the epoch) into ``Message.timestamp``.

    Both sockets have multicast TTL / hop limit 0: nothing leaves the host.

    Parameters
    ----------
    channel
        Multicast group address.
    port
        UDP port.
    receive_own_messages
        Whether frames sent on this bus are also received by it.
    batch
        Whether :meth:`send_batch` packs several frames into one datagram.
    **kwargs
        Passed to :class:`~can.interfaces.udp_multicast.UdpMulticastBus`.
    """

    def __init__(
        self, channel: str, port: int, *, receive_own_messages: bool = False,
        batch: bool = False, **kwargs: Any,
    ) -> None:
        try:
            super().__init__(channel=channel, port=port, hop_limit=0, **kwargs)
        except can.CanInitializationError as e:
            self._is_shutdown = True  # nothing to clean up; keeps __del__ quiet
            cause = e.__cause__ if e.__cause__ is not None else e
            raise TransportError(
                f"cannot join multicast group {channel} on UDP port {port}: {cause} "
                "(expected a multicast route for the group, e.g. "
                "'ip route add 239.0.0.0/8 dev lo', and multicast enabled on that device)"
            ) from e
        self._receive_own = receive_own_messages
        self.batch = batch
        rx = self._multicast._socket
        tx = socket.socket(rx.family, socket.SOCK_DGRAM)
        try:
            _set_hop_limit(tx, 0)
            if rx.family == socket.AF_INET:
                tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            else:
                tx.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_LOOP, 1)
            tx.bind(("", 0))
        except OSError as e:
            tx.close()
            super().shutdown()
            raise TransportError(f"cannot configure the multicast send socket: {e}") from e
        self._tx = tx
        self._tx_port: int = tx.getsockname()[1]
        self._filter_code: Any = None
        if not receive_own_messages and sys.platform == "linux":
            prog, self._filter_code = _own_port_filter(self._tx_port)
            try:
                rx.setsockopt(socket.SOL_SOCKET, _SO_ATTACH_FILTER, prog)
            except OSError:
                self._filter_code = None  # the Python check below still drops them
        self._destination = (channel, port)
        self._tx_timeout: float | None = None
        self._pending: collections.deque[can.Message] = collections.deque()
        self._rx = rx
        self._ancillary = socket.CMSG_SPACE(_TIMESPEC.size)
        self._stamped = bool(self._multicast.timestamp_nanosecond)
        self.channel_info = str(BusSpec("udp_multicast", channel, port))

    @property
    def sockets(self) -> tuple[socket.socket, socket.socket]:
        """The receive socket (bound to the group port) and the send socket."""
        return (self._multicast._socket, self._tx)

    def fileno(self) -> int:
        """The receive socket's file descriptor (readable when frames wait)."""
        return self._rx.fileno()

    def _sendto(self, data: bytes, timeout: float | None) -> None:
        if timeout != self._tx_timeout:
            self._tx.settimeout(timeout)
            self._tx_timeout = timeout
        try:
            sent = self._tx.sendto(data, self._destination)
        except TimeoutError:
            raise can.CanTimeoutError(f"send timed out after {timeout} s") from None
        except OSError as e:
            raise can.CanOperationError(f"failed to send via multicast socket: {e}") from e
        if sent < len(data):
            raise can.CanOperationError(f"sent {sent} of {len(data)} bytes")

    def _check_fd(self, msg: can.Message) -> None:
        if self.protocol is not can.CanProtocol.CAN_FD and msg.is_fd:
            raise can.CanOperationError("cannot send an FD frame on a bus with CAN FD disabled")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send a frame to every member of the group on this host.

        Parameters
        ----------
        msg
            The frame.
        timeout
            Send timeout, s; ``None`` blocks.
        """
        self._check_fd(msg)
        self._sendto(pack_message(msg), timeout)

    def send_batch(self, msgs: Sequence[can.Message], timeout: float | None = None) -> None:
        """Send several frames, in order; one datagram per 64 frames when ``batch``.

        Without ``batch`` this is :meth:`send` per frame.
        """
        if not self.batch or len(msgs) == 1:
            for m in msgs:
                self.send(m, timeout)
            return
        for i in range(0, len(msgs), _MAX_BATCH):
            chunk = msgs[i : i + _MAX_BATCH]
            for m in chunk:
                self._check_fd(m)
            blob = msgpack.packb([_as_dict(m) for m in chunk], use_bin_type=True)
            self._sendto(blob, timeout)

    def _read_datagram(self, block: bool) -> bool:
        """Read one datagram into the pending queue; False when none was waiting."""
        flags = 0 if block else socket.MSG_DONTWAIT
        try:
            if self._stamped:
                data, anc, _, sender = self._rx.recvmsg(4096, self._ancillary, flags)
                stamp = time.time()
                for level, kind, payload in anc:
                    if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS:
                        sec, nsec = _TIMESPEC.unpack(payload[: _TIMESPEC.size])
                        stamp = sec + nsec * 1e-9
            else:  # pragma: no cover - platforms without SO_TIMESTAMPNS
                data, sender = self._rx.recvfrom(4096, flags)
                stamp = time.time()
        except BlockingIOError:
            return False
        except InterruptedError:
            return False
        except OSError as e:
            if e.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
                return False
            raise can.CanOperationError(f"failed to receive from multicast socket: {e}") from e
        own = sender[1] == self._tx_port
        if own and not self._receive_own:
            return True
        try:
            obj = msgpack.unpackb(data, raw=False)
            items = obj if isinstance(obj, list) else [obj]
            msgs = [_message(d, stamp) for d in items]
        except Exception as e:
            raise can.CanOperationError(f"could not unpack received datagram: {e}") from e
        fd_ok = self.protocol is can.CanProtocol.CAN_FD
        for msg in msgs:
            if fd_ok or not msg.is_fd:
                msg.is_rx = not own
                msg.channel = self._destination[0]
                self._pending.append(msg)
        return True

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        # Datagrams skipped here (our own, FD frames on a classic bus) do not end the
        # wait: BusABC.recv(0) gives up after one None, so a non-blocking drain would
        # stall at the first skipped datagram. The overall timeout still holds.
        pending = self._pending
        if pending:
            return pending.popleft(), False
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            while self._read_datagram(block=False):
                if pending:
                    return pending.popleft(), False
            wait = None if deadline is None else deadline - time.monotonic()
            if wait is not None and wait <= 0.0:
                return None, False
            try:
                ready, _, _ = select.select([self._rx], [], [], wait)
            except InterruptedError:
                continue
            except OSError as e:
                raise can.CanOperationError(f"failed to wait for the multicast socket: {e}") \
                    from e
            if not ready:
                return None, False

    def drain(self, limit: int) -> list[can.Message]:
        """Every frame waiting now, at most ``limit`` (non-blocking; no bus filters)."""
        out: list[can.Message] = []
        pending = self._pending
        while len(out) < limit:
            if pending:
                out.append(pending.popleft())
                continue
            if not self._read_datagram(block=False):
                break
        return out

    def shutdown(self) -> None:
        """Close both sockets. Never raises."""
        if self._is_shutdown:
            return
        super().shutdown()
        tx: socket.socket | None = getattr(self, "_tx", None)
        if tx is not None:
            tx.close()


def _as_dict(m: can.Message) -> dict[str, Any]:
    """A frame as python-can's udp_multicast map (see ``pack_message``)."""
    return {
        "timestamp": m.timestamp, "arbitration_id": m.arbitration_id,
        "is_extended_id": m.is_extended_id, "is_remote_frame": m.is_remote_frame,
        "is_error_frame": m.is_error_frame, "channel": m.channel, "dlc": m.dlc,
        "data": m.data, "is_fd": m.is_fd, "bitrate_switch": m.bitrate_switch,
        "error_state_indicator": m.error_state_indicator,
    }


_OPEN: weakref.WeakSet[can.BusABC] = weakref.WeakSet()


def open_buses() -> list[can.BusABC]:
    """Buses opened by :func:`open_bus` and not shut down yet (for leak checks)."""
    return [bus for bus in list(_OPEN) if not bus._is_shutdown]


def _set_hop_limit(sock: socket.socket, hops: int) -> None:
    value = struct.pack("@I", hops)
    if sock.family == socket.AF_INET:
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, value)
    else:
        sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, value)


def _get_hop_limit(sock: socket.socket) -> int:
    if sock.family == socket.AF_INET:
        return sock.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL)
    return sock.getsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS)


def _udp_sockets(bus: can.BusABC) -> list[socket.socket]:
    if isinstance(bus, HostLocalUdpMulticastBus):
        return list(bus.sockets)
    if isinstance(bus, UdpMulticastBus):
        return [bus._multicast._socket]
    raise TypeError(f"expected a udp_multicast bus, got {type(bus).__name__}")


def multicast_hop_limit(bus: can.BusABC) -> int:
    """Read the multicast TTL / hop limit back from a udp_multicast bus's sockets.

    Parameters
    ----------
    bus
        A bus opened with a ``udp_multicast`` spec.

    Returns
    -------
    int
        The largest IPv4 ``IP_MULTICAST_TTL`` / IPv6 ``IPV6_MULTICAST_HOPS`` of the
        bus's sockets, hops (0 for every bus from :func:`open_bus`).

    Raises
    ------
    TypeError
        If ``bus`` is not a udp_multicast bus.
    """
    return max(_get_hop_limit(sock) for sock in _udp_sockets(bus))


def receive_buffer_bytes(bus: can.BusABC) -> int:
    """Receive buffer the kernel granted to a udp_multicast bus, bytes (``SO_RCVBUF``).

    Linux reports twice the requested size (it accounts for bookkeeping overhead).
    """
    sock = _udp_sockets(bus)[0]
    return int(sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))


def _enlarge_rcvbuf(sock: socket.socket, nbytes: int) -> None:
    """Ask for ``nbytes`` of receive buffer; as root past ``net.core.rmem_max``."""
    if sys.platform == "linux":
        try:
            sock.setsockopt(socket.SOL_SOCKET, _SO_RCVBUFFORCE, nbytes)
            return
        except OSError:  # not CAP_NET_ADMIN: fall back to the capped option
            pass
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, nbytes)


def check_bus(spec: BusSpec, sysfs_net: Path = _SYSFS_NET) -> None:
    """Raise :class:`BusUnavailableError` when ``spec``'s bus cannot work here.

    One line each, with the cure: a kernel without SocketCAN, a missing or
    down interface, a multicast group that cannot be joined (no route). The
    ``virtual`` bus always works.

    Raises
    ------
    BusUnavailableError
    """
    if spec.interface == "socketcan":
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
    elif spec.interface == "udp_multicast":
        try:
            bus = open_bus(spec)
        except TransportError as e:
            raise BusUnavailableError(f"bus {spec}: {e}") from e
        bus.shutdown()


def open_bus(
    spec: BusSpec | str | None,
    *,
    receive_own_messages: bool = False,
    rcvbuf_bytes: int = 32 << 20,
    batch: bool = False,
) -> can.BusABC:
    """Open a python-can bus for a spec; the only place that builds one.

    Parameters
    ----------
    spec
        A :class:`BusSpec` or a spec string for :func:`parse_bus_spec`
        (``None`` means ``auto``).
    receive_own_messages
        Whether frames sent on the bus are received by the same bus as well
        (``is_rx=False``). Honoured by all three transports.
    rcvbuf_bytes
        Receive buffer requested for udp_multicast and socketcan, bytes. Both drop
        frames when a burst overflows the buffer; the kernel may grant less (read it
        back with :func:`receive_buffer_bytes` for udp_multicast). Ignored by virtual.
    batch
        udp_multicast only: let :func:`send_frames` pack several frames into one
        datagram (readable only by peers opened with :func:`open_bus`; see
        :class:`HostLocalUdpMulticastBus`). Ignored by the other transports.

    Returns
    -------
    can.BusABC
        The open bus. Shut it down (or use it as a context manager) when done.

    Raises
    ------
    BusSpecError
        If the spec is invalid or asks for a multicast hop limit other than 0.
    TransportError
        If the udp_multicast group cannot be joined (no multicast route) or its
        sockets could not be configured host-local.
    can.CanError
        If python-can cannot open the interface.
    """
    parsed = spec if isinstance(spec, BusSpec) else parse_bus_spec(spec)
    if rcvbuf_bytes <= 0:
        raise ValueError(f"rcvbuf_bytes must be positive, got {rcvbuf_bytes}")
    bus: can.BusABC
    if parsed.interface == "udp_multicast":
        if parsed.hop_limit != 0:
            raise BusSpecError(
                f"refusing udp_multicast with hop_limit={parsed.hop_limit}: expected 0 "
                "(host-local, nothing may leave this host)"
            )
        port = DEFAULT_UDP_PORT if parsed.port is None else parsed.port
        bus = HostLocalUdpMulticastBus(
            parsed.channel, port, receive_own_messages=receive_own_messages, batch=batch
        )
        try:
            _enlarge_rcvbuf(bus.sockets[0], rcvbuf_bytes)
            hops = multicast_hop_limit(bus)
            if hops != 0:
                raise TransportError(
                    f"multicast hop limit of {parsed} reads back as {hops}, expected 0"
                )
        except BaseException:
            bus.shutdown()
            raise
    elif parsed.interface == "socketcan":
        bus = can.Bus(
            interface="socketcan",
            channel=parsed.channel,
            receive_own_messages=receive_own_messages,
        )
        # A raw CAN socket drops frames just like UDP once its (default ~200 KiB,
        # ~280 frames) receive queue is full; measured on vcan0 with a 1000-frame burst.
        sock = getattr(bus, "socket", None)
        if isinstance(sock, socket.socket):
            try:
                _enlarge_rcvbuf(sock, rcvbuf_bytes)
            except BaseException:
                bus.shutdown()
                raise
    else:
        bus = can.Bus(
            interface="virtual",
            channel=parsed.channel,
            receive_own_messages=receive_own_messages,
        )
    _OPEN.add(bus)
    return bus


def _bus_spec_type(text: str) -> BusSpec:
    try:
        return parse_bus_spec(text)
    except BusSpecError as e:
        raise argparse.ArgumentTypeError(str(e)) from e


def add_bus_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--bus SPEC`` (parsed to a :class:`BusSpec`, default ``auto``) to a parser.

    Parameters
    ----------
    parser
        The parser (or subcommand parser) to extend; ``args.bus`` is a :class:`BusSpec`.
    """
    group = parser.add_argument_group("bus arguments")
    group.add_argument(
        "--bus",
        metavar="SPEC",
        type=_bus_spec_type,
        default="auto",
        help=(
            "CAN transport: 'socketcan:<interface>' (e.g. socketcan:vcan0), "
            f"'udp_multicast[:<group>[:<port>]]' (host-local, TTL 0; default group "
            f"{DEFAULT_UDP_GROUP}, port {DEFAULT_UDP_PORT}; IPv6 groups in brackets), "
            f"'virtual[:<channel>]' (in-process only; default channel "
            f"{DEFAULT_VIRTUAL_CHANNEL}) or 'auto'. Default: auto = socketcan on an up "
            "vcan interface if there is one, else udp_multicast."
        ),
    )


def send_frames(bus: can.BusABC, msgs: Sequence[can.Message]) -> None:
    """Send frames in order: one datagram for all of them where the bus batches."""
    if isinstance(bus, HostLocalUdpMulticastBus):
        bus.send_batch(msgs)
        return
    for m in msgs:
        bus.send(m)


def recv_ready(bus: can.BusABC, limit: int = 1 << 30) -> list[can.Message]:
    """Every frame the bus holds right now, at most ``limit`` (never blocks)."""
    if isinstance(bus, HostLocalUdpMulticastBus):
        return bus.drain(limit)
    out: list[can.Message] = []
    while len(out) < limit:
        msg = bus.recv(0.0)
        if msg is None:
            break
        out.append(msg)
    return out


class IdleCores:
    """How many CPU cores this process could spin on without taking one from others.

    :meth:`idle` re-reads ``/proc/stat`` at most every ``interval_s`` and
    returns the cores that were idle over the last interval **plus** the CPU
    this process itself used in it: a process that spins keeps its own core
    busy, and what matters is whether a core would be idle without it. Where
    ``/proc/stat`` is missing it reports 0 (never spin).

    Parameters
    ----------
    interval_s
        Sampling interval, s.
    clock
        Monotonic clock, s.
    """

    def __init__(self, interval_s: float = 0.05, clock: Any = time.monotonic) -> None:
        self.interval_s = interval_s
        self._clock = clock
        self._last_t = -math.inf
        self._last: tuple[int, int] | None = None
        self._last_cpu = 0.0
        self._idle = 0.0
        self._ncpu = os.cpu_count() or 1

    @staticmethod
    def _read() -> tuple[int, int] | None:
        try:
            with open("/proc/stat", "rb") as fh:
                line = fh.readline()
        except OSError:
            return None
        f = [int(x) for x in line.split()[1:]]
        idle = f[3] + (f[4] if len(f) > 4 else 0)
        return idle, sum(f[:8])

    def idle(self) -> float:
        """Idle cores plus this process's own share, over the last interval (0 … ncpu)."""
        now = self._clock()
        if now - self._last_t >= self.interval_s:
            cur = self._read()
            cpu = time.process_time()
            if cur is not None and self._last is not None:
                d_idle, d_total = cur[0] - self._last[0], cur[1] - self._last[1]
                d_wall = now - self._last_t
                if d_total > 0 and d_wall > 0:
                    own = (cpu - self._last_cpu) / d_wall
                    self._idle = min(float(self._ncpu), self._ncpu * d_idle / d_total + own)
            self._last, self._last_t, self._last_cpu = cur, now, cpu
        return self._idle


class Waiter:
    """Wait for frames from a lockstep peer without taking a core the peer needs.

    :meth:`wait` returns every frame that is there at once; otherwise, while the
    machine has an idle core (:class:`IdleCores`), it polls for up to ``spin_s``
    (a frame from the peer is usually due within tens of µs, and blocking costs
    the sender a wake-up of this process); then, or at once when no core is idle,
    it blocks in ``select`` on the bus and the extra file descriptors (e.g. the
    launcher's lifeline or the peer's pidfd) until ``timeout``. On python-can's
    in-process ``virtual`` bus (threads under one GIL) it never spins.

    Parameters
    ----------
    bus
        The bus to wait on.
    spin_s
        Longest poll before blocking, s (0: never spin).
    idle_cores
        Idle-core probe; spinning needs at least ``min_idle`` idle cores.
    min_idle
        Idle cores needed to spin.
    limit
        Most frames returned per call.
    """

    def __init__(
        self, bus: can.BusABC, *, spin_s: float = 300e-6, idle_cores: IdleCores | None = None,
        min_idle: float = 0.6, limit: int = 1 << 30,
    ) -> None:
        self.bus = bus
        self.limit = limit
        virtual = isinstance(bus, can.interfaces.virtual.VirtualBus)
        self.spin_s = 0.0 if virtual else spin_s
        self.idle_cores = idle_cores or IdleCores()
        self.min_idle = min_idle
        self._fd: int | None = None
        if not virtual:
            try:
                self._fd = bus.fileno()
            except (NotImplementedError, AttributeError, OSError):
                self._fd = None
        self.spins = 0
        self.spin_hits = 0
        self.blocks = 0

    def stats(self) -> dict[str, int]:
        """How the waits ended: spins tried, spins that got a frame, blocking waits."""
        return {"spins": self.spins, "spin_hits": self.spin_hits, "blocks": self.blocks}

    def wait(self, timeout: float, extra_fds: Iterable[int] = ()) -> list[can.Message]:
        """Frames available within ``timeout`` s (empty: timed out or an extra fd is ready)."""
        msgs = recv_ready(self.bus, self.limit)
        if msgs:
            return msgs
        if self.spin_s > 0.0 and self.idle_cores.idle() >= self.min_idle:
            self.spins += 1
            clock = time.perf_counter
            end = clock() + min(self.spin_s, timeout)
            while clock() < end:
                msgs = recv_ready(self.bus, self.limit)
                if msgs:
                    self.spin_hits += 1
                    return msgs
        self.blocks += 1
        fds = list(extra_fds)
        if self._fd is None:
            msg = self.bus.recv(timeout)
            return [msg] if msg is not None else []
        try:
            ready, _, _ = select.select([self._fd, *fds], [], [], max(0.0, timeout))
        except InterruptedError:
            return []
        if self._fd in ready:
            return recv_ready(self.bus, self.limit)
        return []


class SendPath(Protocol):
    """What a node sends its frames through (its transmit path).

    :class:`TransportFaults` is one (deliberate transport faults for tests); a
    fault injector that edits frames in the sender's path (drop, corrupt,
    freeze, offset, ...) is another. ``t`` is the node's time of the send
    (simulated seconds), ``counted`` False for protocol traffic whose number
    depends on wall time (requests, copies sent again).
    """

    def send(self, bus: can.BusABC, msgs: Sequence[can.Message], counted: bool = True,
             t: float = 0.0) -> None:
        """Send ``msgs`` on ``bus`` (or what the path makes of them)."""
        ...


class TransportFaults:
    """Deliberate transport faults of one node, for tests of the lockstep protocol.

    The spec is a comma-separated list of items, each naming the ``n``-th call
    of :meth:`send` of this node (counted from 0; in lockstep the plant makes one
    call per segment and the ECU one per answer):

    ``drop@N``
        the frames of call N are not sent (a lost datagram);
    ``dropone@N:I``
        frame I of call N is not sent;
    ``dup@N``
        the frames of call N are sent twice (a duplicated datagram);
    ``delay@N:S``
        call N waits S seconds first (a slow peer).

    >>> TransportFaults("drop@3,delay@10:0.25").items
    {3: [('drop', 0.0)], 10: [('delay', 0.25)]}
    """

    def __init__(self, spec: str = "") -> None:
        self.items: dict[int, list[tuple[str, float]]] = {}
        self.calls = 0
        self.applied = 0
        for part in filter(None, (p.strip() for p in spec.split(","))):
            kind, sep, rest = part.partition("@")
            n_text, _, arg = rest.partition(":")
            if not sep or kind not in ("drop", "dropone", "dup", "delay") or not n_text.isdigit():
                raise ValueError(
                    f"bad transport fault {part!r}; expected drop@N, dropone@N:I, dup@N or "
                    "delay@N:S"
                )
            value = 0.0
            if kind in ("dropone", "delay"):
                try:
                    value = float(arg)
                except ValueError:
                    raise ValueError(f"bad transport fault {part!r}: {arg!r} is not a number") \
                        from None
            self.items.setdefault(int(n_text), []).append((kind, value))

    def send(self, bus: can.BusABC, msgs: Sequence[can.Message], counted: bool = True,
             t: float = 0.0) -> None:
        """Send ``msgs`` (:func:`send_frames`), applying the faults of this call.

        Calls with ``counted=False`` (protocol requests, whose number depends on
        wall time) are sent as they are and do not advance the call count.
        """
        if not counted:
            send_frames(bus, msgs)
            return
        n = self.calls
        self.calls += 1
        todo = self.items.get(n)
        if not todo:
            send_frames(bus, msgs)
            return
        out = list(msgs)
        copies = 1
        for kind, value in todo:
            self.applied += 1
            if kind == "drop":
                out = []
            elif kind == "dropone":
                i = int(value)
                out = [m for j, m in enumerate(out) if j != i]
            elif kind == "dup":
                copies = 2
            elif kind == "delay":
                time.sleep(value)
        for _ in range(copies):
            if out:
                send_frames(bus, out)
