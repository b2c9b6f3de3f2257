"""The ``udp_multicast[:<group>[:<port>]]`` transport: python-can's UDP multicast bus, host-local.

The multicast TTL / hop limit is 0 on both sockets (set, read back, anything else
refused), so nothing leaves the host. IPv4 groups must be in 224.0.0.0/4
(default :data:`DEFAULT_UDP_GROUP`, python-can's ``DEFAULT_GROUP_IPv4``), IPv6
groups in ff00::/8 and written in brackets, e.g. ``udp_multicast:[ff15::1]:43113``.
:class:`HostLocalUdpMulticastBus` sends from a second socket on its own port and
drops its own datagrams by that source port, and reads the kernel's receive stamps.
"""

from __future__ import annotations

import collections
import ctypes
import errno
import ipaddress
import select
import socket
import struct
import sys
import time
from collections.abc import Sequence
from typing import Any

import can
import msgpack
from can.interfaces.udp_multicast import UdpMulticastBus
from can.interfaces.udp_multicast.utils import pack_message

from steer_sil.harness.transport.io import enlarge_rcvbuf
from steer_sil.harness.transport.spec import (
    BusSpec,
    BusSpecError,
    BusUnavailableError,
    Capabilities,
    TransportError,
)

__all__ = [
    "DEFAULT_UDP_GROUP",
    "DEFAULT_UDP_PORT",
    "UDP_MULTICAST",
    "HostLocalUdpMulticastBus",
    "UdpMulticastTransport",
    "multicast_hop_limit",
    "receive_buffer_bytes",
]

#: python-can's ``UdpMulticastBus.DEFAULT_GROUP_IPv4`` (administratively scoped).
DEFAULT_UDP_GROUP = "239.74.163.2"
#: python-can's default UDP port of the multicast bus.
DEFAULT_UDP_PORT = 43113


def _parse_port(text: str) -> int:
    if not text.isdigit() or not 1 <= int(text) <= 65535:
        raise BusSpecError(f"port {text!r} is not an integer in 1..65535")
    return int(text)


def _parse_udp(rest: str | None) -> BusSpec:
    if rest is None:
        return BusSpec("udp_multicast", DEFAULT_UDP_GROUP, DEFAULT_UDP_PORT)
    port_text: str | None = None
    if rest.startswith("["):
        group_text, sep, tail = rest[1:].partition("]")
        if not sep:
            raise BusSpecError("IPv6 group has no closing ']'")
        if tail:
            if not tail.startswith(":"):
                raise BusSpecError(f"expected ':<port>' after the IPv6 group, got {tail!r}")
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
        raise BusSpecError(
            f"group {group_text!r} is not an IP address (IPv6 must be in brackets)"
        ) from None
    if group.version != expected_version:
        raise BusSpecError(f"IPv6 group {group_text!r} must be written in brackets")
    if not group.is_multicast:
        raise BusSpecError(
            f"group {group_text} is not a multicast address "
            "(expected IPv4 in 224.0.0.0/4 or IPv6 in ff00::/8)"
        )
    port = DEFAULT_UDP_PORT if port_text is None else _parse_port(port_text)
    return BusSpec("udp_multicast", str(group), port)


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


class UdpMulticastTransport:
    """``udp_multicast[:<group>[:<port>]]`` (see the module docstring)."""

    name = "udp_multicast"
    form = "udp_multicast[:<group>[:<port>]]"
    help = (f"'udp_multicast[:<group>[:<port>]]' (host-local, TTL 0; default group "
            f"{DEFAULT_UDP_GROUP}, port {DEFAULT_UDP_PORT}; IPv6 groups in brackets)")
    capabilities = Capabilities(
        own_echo=True, kernel_timestamps=True, fd=True, in_process=False,
        timestamps="SO_TIMESTAMPNS receive time stamps of the recorder's UDP socket (taken by "
                   "the kernel at receive)",
    )

    def parse(self, spec: str, rest: str | None) -> BusSpec:
        """``[<group>[:<port>]]``: an IPv4 or bracketed IPv6 multicast group and a port."""
        return _parse_udp(rest)

    def auto(self) -> BusSpec | None:
        """The default group and port."""
        return BusSpec("udp_multicast", DEFAULT_UDP_GROUP, DEFAULT_UDP_PORT)

    def check(self, spec: BusSpec, **options: Any) -> None:
        """The group can be joined (a multicast route): open the bus once."""
        try:
            bus = self.open(spec, receive_own_messages=False, rcvbuf_bytes=32 << 20,
                            batch=False)
        except TransportError as e:
            raise BusUnavailableError(f"bus {spec}: {e}") from e
        bus.shutdown()

    def open(self, spec: BusSpec, *, receive_own_messages: bool, rcvbuf_bytes: int,
             batch: bool) -> can.BusABC:
        """A :class:`HostLocalUdpMulticastBus`, its hop limit read back as 0."""
        if spec.hop_limit != 0:
            raise BusSpecError(
                f"refusing udp_multicast with hop_limit={spec.hop_limit}: expected 0 "
                "(host-local, nothing may leave this host)"
            )
        port = DEFAULT_UDP_PORT if spec.port is None else spec.port
        bus = HostLocalUdpMulticastBus(
            spec.channel, port, receive_own_messages=receive_own_messages, batch=batch
        )
        try:
            enlarge_rcvbuf(bus.sockets[0], rcvbuf_bytes)
            hops = multicast_hop_limit(bus)
            if hops != 0:
                raise TransportError(
                    f"multicast hop limit of {spec} reads back as {hops}, expected 0"
                )
        except BaseException:
            bus.shutdown()
            raise
        return bus

    def private(self, spec: BusSpec, port: int) -> BusSpec | None:
        """The group on ``port`` when the spec names the shared default port."""
        if spec.port == DEFAULT_UDP_PORT:
            return BusSpec(spec.interface, spec.channel, port, spec.hop_limit)
        return None

    def variant(self, spec: BusSpec, tag: str) -> BusSpec | None:
        """None: each variant's run takes a private port itself."""
        return None

    def shared(self, spec: BusSpec) -> bool:
        """True for a port other than the default (a run keeps it: every run hears it)."""
        return spec.port != DEFAULT_UDP_PORT

    def log_channel(self, spec: BusSpec) -> str | None:
        """None: the logical channel."""
        return None


UDP_MULTICAST = UdpMulticastTransport()
