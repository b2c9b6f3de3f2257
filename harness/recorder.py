"""The recorder: every frame on the bus into a python-can log file.

The log is written with python-can's writers (``can.Logger`` picks the format
from the suffix): the default ``bus.log`` is the can-utils ``candump -l``
format, readable by ``canplayer``, ``can.LogReader`` and ``cantools decode``.

In lockstep mode frames are stamped with *simulated* time: ``SIL_Tick(k)``
opens tick k and every following frame gets ``t = k·dt`` until the next tick,
so two lockstep runs give identical logs. In realtime mode frames keep their
receive time stamps (the kernel's, seconds since the epoch).

The recorder stops after the plant's ``SIL_Control`` stop frame (draining what
is still queued for ``linger_s``), or on a stop request; the log is flushed and
closed in every case.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from steer_sil.harness.codec import Codec
from steer_sil.harness.node import Mode, StopFlag

__all__ = ["Recorder", "RecorderResult"]


@dataclass
class RecorderResult:
    """What the recorder reports (``recorder.json``)."""

    frames: int = 0
    first_timestamp: float | None = None
    last_timestamp: float | None = None
    tick_gaps: int = 0
    end_reason: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return dict(self.__dict__)


class Recorder:
    """Write every frame of ``bus`` to ``path``.

    Parameters
    ----------
    bus : can.BusABC
        Open bus (not closed here).
    path : Path
        Log file; the suffix selects the python-can writer (``.log``, ``.asc``,
        ``.blf``, ``.csv``, ...).
    mode : Mode
        Lockstep: stamp simulated time from ``SIL_Tick``.
    stop : StopFlag
        Stop request.
    dt_s : float
        Tick period, for the simulated time stamps.
    linger_s : float
        After the stop frame, keep draining this long (wall s).
    poll_s : float
        Sleep between polls of an empty receive queue (s).
    codec : Codec, optional
        Shared codec (default: a new one for ``eps.dbc``).
    """

    def __init__(
        self,
        bus: can.BusABC,
        path: Path,
        mode: Mode,
        stop: StopFlag,
        *,
        dt_s: float = 1e-3,
        linger_s: float = 0.3,
        poll_s: float = 2e-3,
        codec: Codec | None = None,
    ) -> None:
        self.bus = bus
        self.path = path
        self.mode = mode
        self.stop = stop
        self.dt_s = dt_s
        self.linger_s = linger_s
        self.poll_s = poll_s
        self.codec = codec or Codec("eps")
        self.result = RecorderResult()
        self._tick_id = self.codec.frame_id("SIL_Tick")
        self._ctrl_id = self.codec.frame_id("SIL_Control")

    def run(self) -> RecorderResult:
        """Record until the run ends; returns the counts."""
        writer = can.Logger(str(self.path))
        sim_t = 0.0
        last_tick = -1
        stop_at: float | None = None
        try:
            while True:
                if stop_at is None and self.stop.is_set():
                    self.result.end_reason = self.stop.reason or "stop requested"
                    stop_at = time.monotonic() + min(self.linger_s, 0.1)
                if stop_at is not None and time.monotonic() >= stop_at:
                    break
                msg = self.bus.recv(0.0)
                if msg is None:
                    # Poll, do not block: a receiver blocked on the socket makes every
                    # sender's sendto() wake it (≈ 40 µs of IPI and scheduling per frame
                    # on this VM, on the senders' critical path); a poll costs the
                    # senders nothing and the receive buffer holds seconds of traffic.
                    time.sleep(self.poll_s)
                    continue
                aid = msg.arbitration_id
                if self.mode is Mode.LOCKSTEP:
                    if aid == self._tick_id and len(msg.data) >= 4:
                        k = int.from_bytes(bytes(msg.data[0:4]), "little")
                        if k > last_tick + 1:
                            self.result.tick_gaps += k - last_tick - 1
                        last_tick = max(last_tick, k)
                        sim_t = k * self.dt_s
                    msg.timestamp = sim_t
                writer.on_message_received(msg)
                self.result.frames += 1
                if self.result.first_timestamp is None:
                    self.result.first_timestamp = msg.timestamp
                self.result.last_timestamp = msg.timestamp
                if aid == self._ctrl_id and stop_at is None and len(msg.data) >= 1:
                    if msg.data[0] in (2, 3):
                        self.result.end_reason = "SIL_Control stop received"
                        stop_at = time.monotonic() + self.linger_s
        finally:
            writer.stop()
        return self.result
