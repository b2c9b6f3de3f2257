"""XCP on CAN: an ECU's XCP slave on a python-can bus, with a request and a response id.

:class:`XcpOnCan` binds an :class:`~steer_sil.ecu.xcp_slave.XcpSlave` to two CAN
identifiers (XCP on CAN, ASAM MCD-1 XCP 1.x part 3): the master sends its command
packets on the **request id** (master → slave, CMD), the slave answers and sends
its DAQ packets on the **response id** (slave → master, RES/ERR/DAQ), one packet
per classic CAN frame (at most 8 bytes). Defaults: request 0x7B0, response
0x7B1 (:data:`DEFAULT_REQUEST_ID`, :data:`DEFAULT_RESPONSE_ID`), 11-bit ids,
500 kbit/s as the A2L states it; they are not in the bundled DBCs (the matrices
list what the plant and the ECU exchange; an integrator adds the two frames).

The binding is thread-safe: :class:`XcpServer` serves commands from a bus in a
thread of its own while the ECU's cycle loop calls :meth:`XcpOnCan.cycle_boundary`
(calibration writes taken) and :meth:`XcpOnCan.on_events` (DAQ); one lock keeps a
command from running in the middle of a cycle's sampling.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import can

from steer_sil.ecu.xcp_slave import MAX_CTO, XcpSlave

__all__ = [
    "DEFAULT_BITRATE",
    "DEFAULT_REQUEST_ID",
    "DEFAULT_RESPONSE_ID",
    "XcpCanSettings",
    "XcpOnCan",
    "XcpServer",
]

DEFAULT_REQUEST_ID = 0x7B0
"""Master → slave (commands), 11-bit."""
DEFAULT_RESPONSE_ID = 0x7B1
"""Slave → master (responses, error packets, DAQ), 11-bit."""
DEFAULT_BITRATE = 500_000
"""The baud rate the A2L states, bit/s (the SIL buses have none of their own)."""


@dataclass(frozen=True, slots=True)
class XcpCanSettings:
    """The CAN side of an ECU's XCP slave.

    Parameters
    ----------
    request_id : int
        CAN id of the master's commands (master → slave).
    response_id : int
        CAN id of the slave's responses and DAQ packets (slave → master).
    extended : bool
        29-bit ids (default: 11-bit).
    bitrate : int
        Baud rate the A2L states, bit/s.
    pad : bool
        Send every slave frame with 8 bytes (padded with 0x00) instead of its
        packet's length (XCP on CAN's ``MAX_DLC_REQUIRED``).

    Raises
    ------
    ValueError
        An id out of its range, or the two ids equal.
    """

    request_id: int = DEFAULT_REQUEST_ID
    response_id: int = DEFAULT_RESPONSE_ID
    extended: bool = False
    bitrate: int = DEFAULT_BITRATE
    pad: bool = False

    def __post_init__(self) -> None:
        top = (1 << 29) - 1 if self.extended else 0x7FF
        for name in ("request_id", "response_id"):
            v = getattr(self, name)
            if not 0 <= v <= top:
                raise ValueError(f"XcpCanSettings.{name} must be within [0, 0x{top:X}] "
                                 f"({'29' if self.extended else '11'}-bit), got 0x{v:X}")
        if self.request_id == self.response_id:
            raise ValueError(f"XcpCanSettings: request_id and response_id must differ, both "
                             f"0x{self.request_id:X}")
        if not 10_000 <= self.bitrate <= 1_000_000:
            raise ValueError(f"XcpCanSettings.bitrate must be within [10000, 1000000] bit/s, "
                             f"got {self.bitrate}")


class XcpOnCan:
    """An XCP slave on two CAN ids (see the module docstring).

    Parameters
    ----------
    slave : XcpSlave
    settings : XcpCanSettings, optional
    apply : callable, optional
        What :meth:`cycle_boundary` runs under the lock (the ECU image's ``apply``:
        calibration writes taken).
    """

    def __init__(self, slave: XcpSlave, settings: XcpCanSettings | None = None,
                 apply: Callable[[], object] | None = None) -> None:
        self.slave = slave
        self.settings = settings if settings is not None else XcpCanSettings()
        self.lock = threading.Lock()
        self._apply = apply
        self.frames_in = 0
        """Command frames taken."""
        self.frames_out = 0
        """Frames made (responses and DAQ)."""

    def accepts(self, msg: can.Message) -> bool:
        """Whether ``msg`` is a command frame for this slave."""
        s = self.settings
        return (msg.arbitration_id == s.request_id and bool(msg.is_extended_id) == s.extended
                and not msg.is_remote_frame and not msg.is_error_frame)

    def _frames(self, packets: Iterable[bytes]) -> list[can.Message]:
        s = self.settings
        out = []
        for p in packets:
            data = p.ljust(MAX_CTO, b"\x00") if s.pad else p
            out.append(can.Message(arbitration_id=s.response_id, is_extended_id=s.extended,
                                   data=data, is_fd=False))
        self.frames_out += len(out)
        return out

    def on_frame(self, msg: can.Message, t: float) -> list[can.Message]:
        """The answer to a command frame received at ECU time ``t`` (s); [] if not one."""
        if not self.accepts(msg):
            return []
        self.frames_in += 1
        with self.lock:
            return self._frames(self.slave.command(bytes(msg.data), t))

    @contextmanager
    def cycle_boundary(self) -> Iterator[None]:
        """Hold the lock for one ECU cycle: the image's ``apply`` first, then the cycle."""
        with self.lock:
            if self._apply is not None:
                self._apply()
            yield

    def on_events(self, channels: Iterable[int], t: float) -> list[can.Message]:
        """The DAQ frames of event ``channels`` at ECU time ``t`` (s), in channel order.

        Call it inside :meth:`cycle_boundary` (it does not take the lock itself).
        """
        out: list[can.Message] = []
        for ch in channels:
            out += self._frames(self.slave.event(ch, t))
        return out


class XcpServer:
    """Serves an :class:`XcpOnCan`'s commands from a bus, in a thread of its own.

    Parameters
    ----------
    bus : can.BusABC
        An open bus (not closed here). The server takes every frame it receives,
        so give it a bus of its own (python-can's ``virtual`` bus: another
        instance on the channel; SocketCAN: its own socket).
    binding : XcpOnCan
    now : callable
        The ECU time, s, a command is served at (e.g. the ECU node's simulated time).
    poll_s : float
        Longest wait for a frame before it looks at its stop flag, s.

    Examples
    --------
    ``with XcpServer(bus, binding, lambda: ecu_time):`` serves until the block ends.
    """

    def __init__(self, bus: can.BusABC, binding: XcpOnCan, now: Callable[[], float],
                 poll_s: float = 0.05) -> None:
        self.bus = bus
        self.binding = binding
        self.now = now
        self.poll_s = poll_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="xcp-server", daemon=True)
        self.error: BaseException | None = None

    def start(self) -> XcpServer:
        """Start serving."""
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving and wait for the thread; re-raise what ended it, if anything."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        if self.error is not None:
            raise RuntimeError(f"the XCP server failed: {self.error}") from self.error

    def __enter__(self) -> XcpServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                msg = self.bus.recv(self.poll_s)
                if msg is None:
                    continue
                for r in self.binding.on_frame(msg, self.now()):
                    self.bus.send(r)
        except BaseException as e:  # reported by stop()
            self.error = e
