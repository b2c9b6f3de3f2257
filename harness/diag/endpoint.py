"""The ECU's diagnostic endpoint: a :class:`~steer_sil.ecu.uds.UdsServer` on ISO-TP.

can-isotp's transport layer (``isotp.TransportLayerLogic``, ISO 15765-2 normal
addressing with 11-bit ids, frames padded to 8 bytes with 0xCC) runs without
threads of its own: the ECU node gives every frame of a diagnostic id to
:meth:`DiagEndpoint.feed` and calls :meth:`DiagEndpoint.service` whenever it is
awake; the endpoint then moves the transport's state machines, hands each
reassembled request to the server with the node's time, and sends the server's
responses. The node's bus is the one the ECU runs on (python-can), and the
endpoint sends on it directly, not through the node's send path: diagnostic
frames are no part of a cycle's output and no fault of the scenario edits them.

* physical requests: ``UDS_PhysReq`` (multi-frame: the endpoint answers the first
  frame with a flow control, block size 0, STmin 0);
* functional requests: ``UDS_FuncReq`` (single frames; ISO 14229-1's functional
  silence for some NRCs applies);
* responses: ``UDS_Resp``, to both (a multi-frame response waits for the tester's
  flow control on ``UDS_PhysReq``).

ISO-TP's own timers (N_Bs, N_Cr: 1 s; the tester's STmin) run on the wall clock,
as a transport does; the server's time is the node's (simulated in lockstep).
"""

from __future__ import annotations

import collections
from collections.abc import Callable

import can
import isotp

from steer_sil.ecu.uds import UdsServer
from steer_sil.harness.can.diag import DiagIds

__all__ = ["PADDING", "DiagEndpoint"]

PADDING = 0xCC
"""The byte the endpoint pads its frames with to 8 bytes."""

_PARAMS = {"stmin": 0, "blocksize": 0, "tx_padding": PADDING, "tx_data_length": 8,
           "rx_flowcontrol_timeout": 1000, "rx_consecutive_frame_timeout": 1000}


class DiagEndpoint:
    """The UDS server of an ECU node behind can-isotp's transport layer.

    Parameters
    ----------
    server : UdsServer
    ids : DiagIds
        The matrix's diagnostic ids.
    send : callable
        Puts one frame on the bus.

    Attributes
    ----------
    requests, responses : int
        Requests served, responses sent.
    """

    def __init__(self, server: UdsServer, ids: DiagIds,
                 send: Callable[[can.Message], None]) -> None:
        self.server = server
        self.ids = ids
        self._send = send
        self._rx: dict[int, collections.deque[isotp.CanMessage]] = {
            ids.physical: collections.deque(), ids.functional: collections.deque()}
        phys = isotp.Address(isotp.AddressingMode.Normal_11bits, txid=ids.response,
                             rxid=ids.physical)
        func = isotp.Address(isotp.AddressingMode.Normal_11bits, txid=ids.response,
                             rxid=ids.functional)
        self._phys = isotp.TransportLayerLogic(self._reader(ids.physical), self._tx, phys,
                                               params=dict(_PARAMS))
        self._func = isotp.TransportLayerLogic(self._reader(ids.functional), self._tx, func,
                                               params=dict(_PARAMS))
        self.requests = 0
        self.responses = 0

    def _reader(self, rxid: int) -> Callable[[float], isotp.CanMessage | None]:
        queue = self._rx[rxid]

        def rxfn(timeout: float) -> isotp.CanMessage | None:
            return queue.popleft() if queue else None

        return rxfn

    def _tx(self, msg: isotp.CanMessage) -> None:
        self._send(can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data),
                               is_extended_id=False, is_fd=False))

    @property
    def frame_ids(self) -> frozenset[int]:
        """The request ids the endpoint takes (:meth:`feed`)."""
        return frozenset(self._rx)

    def feed(self, msg: can.Message) -> bool:
        """Take a received frame; False when it is none of the request ids."""
        if msg.is_extended_id:
            return False
        queue = self._rx.get(msg.arbitration_id)
        if queue is None:
            return False
        queue.append(isotp.CanMessage(arbitration_id=msg.arbitration_id, data=bytes(msg.data),
                                      extended_id=False))
        return True

    def service(self, t: float) -> None:
        """At node time ``t`` (s): move the transport, serve requests, send responses."""
        for stack, functional in ((self._phys, False), (self._func, True)):
            stack.process()
            while True:
                request = stack.recv()
                if request is None:
                    break
                self.requests += 1
                for response in self.server.request(bytes(request), t, functional=functional):
                    self._respond(response)
        for response in self.server.poll(t):
            self._respond(response)
        self._phys.process()

    def _respond(self, data: bytes) -> None:
        self.responses += 1
        self._phys.send(data)
        self._phys.process()

    @property
    def idle(self) -> bool:
        """Nothing to do until a frame comes: not :attr:`busy`, the default session (no
        S3 timer running)."""
        return not self.busy and self.server.session == 1

    @property
    def busy(self) -> bool:
        """A transfer is under way or a response pending: call :meth:`service` again soon."""
        return (self._phys.transmitting() or self._phys.is_rx_active()
                or self._func.is_rx_active() or self.server.busy
                or any(self._rx.values()))
