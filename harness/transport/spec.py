"""A parsed ``--bus`` spec, what a transport can do, and the transport errors.

A spec names a transport (the python-can interface) and its channel:
``socketcan:<interface>``, ``udp_multicast[:<group>[:<port>]]``,
``virtual[:<channel>]``, ``auto``. The transports themselves parse, check and open
it (:mod:`steer_sil.harness.transport`).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["BusSpec", "BusSpecError", "BusUnavailableError", "Capabilities", "TransportError"]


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
        Transport name, a python-can interface: ``"socketcan"``, ``"udp_multicast"``,
        ``"virtual"`` or one registered in the entry-point group ``steer_sil.transports``.
    channel
        Network interface name (socketcan), multicast group address (udp_multicast)
        or in-process channel name (virtual).
    port
        UDP port for udp_multicast, ``None`` otherwise.
    hop_limit
        Multicast TTL / hop limit, hops. Must be 0: the udp_multicast transport
        refuses anything else because nothing may leave the host.
    """

    interface: str
    channel: str
    port: int | None = None
    hop_limit: int = 0

    def __str__(self) -> str:
        """Canonical spec string, parseable by :func:`steer_sil.harness.transport.parse_bus_spec`.

        A channel with a port is an address (an IPv6 group goes in brackets).

        >>> str(BusSpec("udp_multicast", "ff15::1", 43113)), str(BusSpec("virtual", "a:b"))
        ('udp_multicast:[ff15::1]:43113', 'virtual:a:b')
        """
        if self.port is None:
            return f"{self.interface}:{self.channel}"
        channel = f"[{self.channel}]" if ":" in self.channel else self.channel
        return f"{self.interface}:{channel}:{self.port}"


@dataclass(frozen=True, slots=True)
class Capabilities:
    """What a transport's bus can do.

    Attributes
    ----------
    own_echo : bool
        Frames sent on a bus can be received by that same bus
        (``receive_own_messages``, marked ``is_rx=False``).
    kernel_timestamps : bool
        Received frames carry the kernel's receive time stamp (``SO_TIMESTAMPNS``);
        else the sender's ``time.time()``.
    fd : bool
        The bus carries CAN FD frames.
    in_process : bool
        Every node on the bus lives in one process (the launcher runs the nodes
        as threads); else each node may be its own process.
    timestamps : str
        Where the receive time stamps come from, in a sentence (``summary.json``).
    """

    own_echo: bool
    kernel_timestamps: bool
    fd: bool
    in_process: bool
    timestamps: str = ""
