"""Sending and receiving on any transport's bus: batches, drains, and waiting without a core."""

from __future__ import annotations

import math
import os
import select
import socket
import sys
import time
from collections.abc import Iterable, Sequence
from typing import Any

import can
import can.interfaces.virtual

__all__ = ["IdleCores", "Waiter", "enlarge_rcvbuf", "recv_ready", "send_frames"]

#: Linux ``SO_RCVBUFFORCE`` (asm-generic/socket.h); Python's socket module lacks it.
_SO_RCVBUFFORCE = 33


def enlarge_rcvbuf(sock: socket.socket, nbytes: int) -> None:
    """Ask for ``nbytes`` of receive buffer; as root past ``net.core.rmem_max``."""
    if sys.platform == "linux":
        try:
            sock.setsockopt(socket.SOL_SOCKET, _SO_RCVBUFFORCE, nbytes)
            return
        except OSError:  # not CAP_NET_ADMIN: fall back to the capped option
            pass
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, nbytes)


def send_frames(bus: can.BusABC, msgs: Sequence[can.Message]) -> None:
    """Send frames in order: one datagram for all of them where the bus batches."""
    send_batch = getattr(bus, "send_batch", None)  # a bus that packs frames into datagrams
    if send_batch is not None:
        send_batch(msgs)
        return
    for m in msgs:
        bus.send(m)


def recv_ready(bus: can.BusABC, limit: int = 1 << 30) -> list[can.Message]:
    """Every frame the bus holds right now, at most ``limit`` (never blocks)."""
    drain = getattr(bus, "drain", None)  # a bus that reads its datagrams without blocking
    if drain is not None:
        out: list[can.Message] = drain(limit)
        return out
    out = []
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
