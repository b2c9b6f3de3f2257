"""Transports: the python-can buses steer-sil runs on, chosen by one ``--bus SPEC``.

The one place that builds a python-can bus. Every other component takes a
:class:`can.BusABC`; the CLI and the launchers turn a spec string into a bus with
:func:`open_bus`. Like python-can's interface registry (``can.interfaces.BACKENDS``
plus the ``can.interface`` entry-point group), the built-in transports are listed
by name and module (:data:`BUILTIN`, one module each), third-party ones register
in the entry-point group ``steer_sil.transports``::

    # pyproject.toml of a third-party distribution
    [project.entry-points."steer_sil.transports"]
    mybus = "my_package.transport:TRANSPORT"

and each is loaded when first asked for. A transport (:class:`Transport`) parses
the rest of its spec, checks that its bus can work on this machine, opens it, and
states its :class:`Capabilities`; no code outside this package compares a
transport's name.

Accepted specs (see :func:`accepted_forms`):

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
>>> capabilities("virtual:x").in_process, capabilities("socketcan:vcan0").kernel_timestamps
(True, True)
"""

from __future__ import annotations

import argparse
import weakref
from typing import Any, Protocol, runtime_checkable

import can

from steer_sil.harness.registry import entry_points, load_target
from steer_sil.harness.transport.spec import (
    BusSpec,
    BusSpecError,
    BusUnavailableError,
    Capabilities,
    TransportError,
)

__all__ = [
    "BUILTIN",
    "ENTRY_POINT_GROUP",
    "BusSpec",
    "BusSpecError",
    "BusUnavailableError",
    "Capabilities",
    "Transport",
    "TransportError",
    "accepted_forms",
    "add_bus_argument",
    "available",
    "capabilities",
    "check_bus",
    "get",
    "is_bus_spec",
    "log_channel",
    "open_bus",
    "open_buses",
    "parse_bus_spec",
    "private_spec",
    "register",
    "shared_medium",
    "variant_spec",
]

ENTRY_POINT_GROUP = "steer_sil.transports"

BUILTIN: dict[str, str] = {
    "socketcan": "steer_sil.harness.transport.socketcan:SOCKETCAN",
    "udp_multicast": "steer_sil.harness.transport.udp_multicast:UDP_MULTICAST",
    "virtual": "steer_sil.harness.transport.virtual:VIRTUAL",
}
"""Built-in transports: name → ``module:attribute``, in the order of the accepted forms."""

AUTO_ORDER = ("socketcan", "udp_multicast")
"""``auto`` takes the first of these whose :meth:`Transport.auto` offers a bus."""


@runtime_checkable
class Transport(Protocol):
    """One kind of bus (see the module docstring).

    Attributes
    ----------
    name : str
        The spec's first part (``udp_multicast``), the python-can interface name.
    form : str
        The accepted spec form, for error texts (``"virtual[:<channel>]"``).
    help : str
        The form with its defaults, for ``--bus`` help.
    capabilities : Capabilities
    """

    name: str
    form: str
    help: str
    capabilities: Capabilities

    def parse(self, spec: str, rest: str | None) -> BusSpec:
        """The spec from what follows ``name:`` (None: nothing followed; raise ``BusSpecError``)."""
        ...

    def auto(self) -> BusSpec | None:
        """The bus ``auto`` would take of this transport here, or None."""
        ...

    def check(self, spec: BusSpec, **options: Any) -> None:
        """Raise ``BusUnavailableError`` (one line with the cure) when the bus cannot work here."""
        ...

    def open(self, spec: BusSpec, *, receive_own_messages: bool, rcvbuf_bytes: int,
             batch: bool) -> can.BusABC:
        """Open the bus of ``spec``."""
        ...

    def private(self, spec: BusSpec, port: int) -> BusSpec | None:
        """A channel of one run alone for a spec of the transport's shared default, or None."""
        ...

    def variant(self, spec: BusSpec, tag: str) -> BusSpec | None:
        """A channel of its own for a campaign variant run in this process, or None."""
        ...

    def shared(self, spec: BusSpec) -> bool:
        """Whether every run on ``spec`` hears every other (parallel runs would mix)."""
        ...

    def log_channel(self, spec: BusSpec) -> str | None:
        """The channel name a log of this bus records (None: the logical ``can0``)."""
        ...


_loaded: dict[str, Transport] = {}
_registered: dict[str, Transport] = {}


def available() -> list[str]:
    """Names of the transports: the built-in ones first, then entry points and registered ones."""
    names = list(BUILTIN)
    for name in [*entry_points(ENTRY_POINT_GROUP), *_registered]:
        if name not in names:
            names.append(name)
    return names


def register(transport: Transport, *, replace: bool = False) -> None:
    """Add a transport in code (tests, notebooks); ``replace`` to override a name."""
    if not isinstance(transport, Transport):
        raise TypeError(f"expected a Transport, got {type(transport).__name__}")
    if transport.name in available() and not replace:
        raise ValueError(f"a transport {transport.name!r} exists; pass replace=True")
    _registered[transport.name] = transport
    _loaded.pop(transport.name, None)


def get(name: str) -> Transport:
    """The transport of that name (loaded on first use).

    Raises
    ------
    BusSpecError
        No such transport, or its entry point does not give a :class:`Transport`.
    """
    if name in _registered:
        return _registered[name]
    found = _loaded.get(name)
    if found is not None:
        return found
    target: str | None = BUILTIN.get(name)
    where = f"built-in transport {name!r}"
    if target is None:
        ep = entry_points(ENTRY_POINT_GROUP).get(name)
        if ep is None:
            raise BusSpecError(f"unknown transport {name!r}; expected one of "
                               f"{', '.join(available())}")
        target, where = ep.value, f"entry point {name!r} of {ENTRY_POINT_GROUP}"
    try:
        obj = load_target(target)
    except Exception as e:
        raise BusSpecError(f"{where} ({target}) does not load: {type(e).__name__}: {e}") from e
    if not isinstance(obj, Transport):
        raise BusSpecError(f"{where} ({target}) is a {type(obj).__name__}, not a Transport")
    _loaded[name] = obj
    return obj


def accepted_forms() -> str:
    """The spec forms, as listed in error messages and ``--bus`` help."""
    return ", ".join([*(get(n).form for n in available()), "auto"])


def _spec_error(spec: str, reason: str) -> BusSpecError:
    return BusSpecError(f"invalid bus spec {spec!r}: {reason}; accepted forms: {accepted_forms()}")


def parse_bus_spec(spec: str | None) -> BusSpec:
    """Parse a ``--bus`` spec.

    Parameters
    ----------
    spec
        One of the accepted forms (:func:`accepted_forms`); ``None``, ``""`` and
        ``"auto"`` mean ``auto``.

    Returns
    -------
    BusSpec
        The parsed spec; ``auto`` is resolved by the transports of :data:`AUTO_ORDER`.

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
        for name in AUTO_ORDER:
            found = get(name).auto()
            if found is not None:
                return found
        raise BusSpecError("auto: no transport offers a bus here")  # pragma: no cover
    kind, sep, rest_text = text.partition(":")
    if kind not in available():
        raise _spec_error(text, f"unknown interface {kind!r}")
    try:
        return get(kind).parse(text, rest_text if sep else None)
    except BusSpecError as e:
        raise _spec_error(text, str(e)) from None


def is_bus_spec(text: str) -> bool:
    """Whether ``text`` names a transport (``name`` or ``name:...``) or is ``auto``.

    >>> is_bus_spec("virtual:x"), is_bus_spec("vcan0")
    (True, False)
    """
    kind = text.partition(":")[0]
    return kind == "auto" or kind in available()


def _transport(spec: BusSpec | str) -> Transport:
    return get(spec.interface if isinstance(spec, BusSpec) else spec.partition(":")[0])


def capabilities(spec: BusSpec | str) -> Capabilities:
    """The capabilities of a spec's transport (a :class:`BusSpec` or a spec string)."""
    return _transport(spec).capabilities


def check_bus(spec: BusSpec, **options: Any) -> None:
    """Raise :class:`BusUnavailableError` when ``spec``'s bus cannot work here.

    One line each, with the cure: a kernel without SocketCAN, a missing or down
    interface, a multicast group that cannot be joined (no route). The ``virtual``
    bus always works. ``options`` go to the transport's check (e.g. ``sysfs_net``
    of socketcan).

    Raises
    ------
    BusUnavailableError
    """
    _transport(spec).check(spec, **options)


def private_spec(spec: BusSpec, port: int) -> BusSpec | None:
    """A channel of one run alone when ``spec`` is its transport's shared default, or None."""
    return _transport(spec).private(spec, port)


def variant_spec(bus: str, tag: str) -> str:
    """A campaign variant's bus: a channel of its own where runs share this process.

    >>> variant_spec("virtual", "v1"), variant_spec("udp_multicast", "v1")
    ('virtual:steer-sil-v1', 'udp_multicast')
    """
    spec = parse_bus_spec(bus)
    own = _transport(spec).variant(spec, tag)
    return bus if own is None else str(own)


def shared_medium(spec: BusSpec) -> bool:
    """Whether every run on ``spec`` hears every other (parallel runs would mix)."""
    return _transport(spec).shared(spec)


def log_channel(spec: BusSpec) -> str | None:
    """The channel a bus log of ``spec`` records (None: the logical channel)."""
    return _transport(spec).log_channel(spec)


_OPEN: weakref.WeakSet[can.BusABC] = weakref.WeakSet()


def open_buses() -> list[can.BusABC]:
    """Buses opened by :func:`open_bus` and not shut down yet (for leak checks)."""
    return [bus for bus in list(_OPEN) if not bus._is_shutdown]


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
        (``is_rx=False``). Honoured by all three built-in transports.
    rcvbuf_bytes
        Receive buffer requested for udp_multicast and socketcan, bytes. Both drop
        frames when a burst overflows the buffer; the kernel may grant less (read it
        back with :func:`~steer_sil.harness.transport.udp_multicast.receive_buffer_bytes`
        for udp_multicast). Ignored by virtual.
    batch
        udp_multicast only: let :func:`~steer_sil.harness.transport.io.send_frames`
        pack several frames into one datagram (readable only by peers opened with
        :func:`open_bus`). Ignored by the other transports.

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
    bus = _transport(parsed).open(parsed, receive_own_messages=receive_own_messages,
                                  rcvbuf_bytes=rcvbuf_bytes, batch=batch)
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
            "CAN transport: " + ", ".join(get(n).help for n in available()) + " or 'auto'. "
            "Default: auto = socketcan on an up vcan interface if there is one, else "
            "udp_multicast."
        ),
    )
