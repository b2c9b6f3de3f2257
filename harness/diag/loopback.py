"""A udsoncan connection straight to a :class:`~steer_sil.ecu.uds.UdsServer`, no bus.

:class:`ServerConnection` hands each request to the server in the caller's thread
and queues its responses; while the client waits for a response (after a 0x78, or
for a negative response to a suppressed request) it advances the server's time in
steps of :attr:`ServerConnection.step_s` simulated seconds instead of waiting on a
clock. A udsoncan ``Client`` on it talks to the service logic deterministically,
for tests and for the replays.
"""

from __future__ import annotations

import queue

from udsoncan.connections import QueueConnection
from udsoncan.exceptions import TimeoutException

from steer_sil.ecu.uds import UdsServer

__all__ = ["ServerConnection"]


class ServerConnection(QueueConnection):
    """A connection whose other end is ``server`` (see the module docstring).

    Parameters
    ----------
    server : UdsServer
    t0_s : float
        The server time of the first request, s.
    step_s : float
        Simulated time per poll while the client waits, s.
    functional : bool
        Requests are functionally addressed.

    Attributes
    ----------
    t_s : float
        The server's time, s: advance it to let time pass between requests.
    """

    def __init__(self, server: UdsServer, t0_s: float = 0.0, step_s: float = 0.01,
                 *, functional: bool = False) -> None:
        super().__init__(name="steer-sil-server")
        self.server = server
        self.t_s = t0_s
        self.step_s = step_s
        self.functional = functional
        self.open()

    def specific_send(self, payload: bytes, timeout: float | None = None) -> None:
        """Serve ``payload`` at :attr:`t_s` and queue the responses."""
        for r in self.server.request(bytes(payload), self.t_s, functional=self.functional):
            self.fromuserqueue.put(r)

    def specific_wait_frame(self, timeout: float | None = None) -> bytes | None:
        """The next response; lets up to ``timeout`` (s) of server time pass for it.

        Raises
        ------
        TimeoutException
            No response within ``timeout`` of server time.
        """
        limit = self.t_s + (1.0 if timeout is None else timeout)
        while True:
            try:
                return bytes(self.fromuserqueue.get_nowait())
            except queue.Empty:
                pass
            if self.t_s >= limit:
                raise TimeoutException(  # type: ignore[no-untyped-call]
                    f"no response within {timeout} s of server time")
            self.t_s += self.step_s
            for r in self.server.poll(self.t_s):
                self.fromuserqueue.put(r)
