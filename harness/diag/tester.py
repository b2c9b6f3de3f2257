"""The run's tester: a scenario's ``[[diag]]`` requests sent at their times, on ISO-TP.

:class:`StepTester` is driven by the plant node, tick by tick, and never by a
clock or a thread of its own: at each tick the node asks it for the frames to
send (:meth:`StepTester.frames`) and gives it the ECU's response frames it
received (:meth:`StepTester.receive`). The ISO-TP framing is can-isotp's
(``isotp.TransportLayerLogic`` with queues, as the ECU's endpoint): normal
addressing, 11-bit ids, frames padded to 8 bytes with 0xCC, flow control block
size 0 and STmin 0, so a transfer's consecutive frames all go out at the tick
its flow control arrived.

In lockstep the node puts the frames into the segment of the tick (they count
in the ``SIL_Tick`` and its digest) and hands the tester the response frames of
the ECU's answers, so the requests, the responses and the ticks they are at are
the same in every run. In realtime the node sends them at its tick on the clock
and hands over the response frames as they arrive.

An XCP step (``xcp = "download NAME VALUE"``) is a short sequence of XCP on CAN
commands on ``XCP_Req``, one per frame padded to 8 bytes, each sent at the tick
after the previous one's response (``XCP_Resp``): ``CONNECT``, ``SET_MTA`` to
the value's address, ``DOWNLOAD`` of its bytes (at most 6 per command). The
address and the bytes come from the ECU's memory table (the one its A2L is made
from), looked up by the node (``xcp_value``).

A step's request goes out at the first tick at or after its ``at_s``, once the
step before has had its final response (a response pending, 0x7F SID 0x78, is
not final) or, without one, :data:`WAIT_S` after that one went out (P2*server
after its last response pending). What the steps got is
judged from the bus log (:mod:`steer_sil.harness.diag.steps`), not from here;
:meth:`StepTester.report` says what the tester saw, for the plant's report.
"""

from __future__ import annotations

import collections
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import can
import isotp

from steer_sil.ecu.uds import P2_S, P2_STAR_S
from steer_sil.harness.can.diag import DiagIds
from steer_sil.harness.scenario.diag import DiagStep

__all__ = ["PADDING", "WAIT_S", "StepTester", "xcp_download"]

PADDING = 0xCC
"""The byte the tester pads its frames with to 8 bytes."""

_PARAMS = {"stmin": 0, "blocksize": 0, "tx_padding": PADDING, "tx_data_length": 8,
           "rx_flowcontrol_timeout": 1000, "rx_consecutive_frame_timeout": 1000}
_PENDING = 0x78
WAIT_S = 5 * P2_S
"""How long a step's request waits at most for the first response to the step before, s
of run time (five times P2server); then it goes out all the same (a suppressed or lost
response). After a response pending it waits up to P2*server (:data:`P2_STAR_S`) from
that one."""


@dataclass
class _Seen:
    """What the tester saw of one step."""

    sent_at_s: float | None = None
    responses: list[tuple[float, bytes]] = field(default_factory=list)
    final: bool = False

    def give_up_at(self) -> float:
        """When the step after this one goes out without this one's final response, s."""
        if self.responses:
            return self.responses[-1][0] + P2_STAR_S  # after a response pending
        return (self.sent_at_s or 0.0) + WAIT_S


class StepTester:
    """The tester of a scenario's ``[[diag]]`` steps (see the module docstring).

    Parameters
    ----------
    steps : sequence of DiagStep
        The scenario's steps, in time order.
    ids : DiagIds
        The matrix's diagnostic ids.
    """

    def __init__(self, steps: Sequence[DiagStep], ids: DiagIds,
                 xcp: tuple[int, int] | None = None,
                 xcp_value: Callable[[str, float], tuple[int, bytes]] | None = None) -> None:
        self.steps = tuple(steps)
        self.ids = ids
        self.xcp_ids = xcp
        self._xcp_commands: dict[int, list[bytes]] = {}
        for i, step in enumerate(self.steps):
            if step.xcp is not None:
                if xcp is None or xcp_value is None:
                    raise ValueError(f"diag.{i}: the matrix or the ECU has no XCP")
                self._xcp_commands[i] = xcp_download(*xcp_value(*step.xcp_download))
        self._xcp_queue: list[bytes] = []
        self._xcp_waiting = False
        self._out: list[can.Message] = []
        self._rx: collections.deque[isotp.CanMessage] = collections.deque()
        phys = isotp.Address(isotp.AddressingMode.Normal_11bits, txid=ids.physical,
                             rxid=ids.response)
        func = isotp.Address(isotp.AddressingMode.Normal_11bits, txid=ids.functional,
                             rxid=ids.response)
        self._phys = isotp.TransportLayerLogic(self._rxfn, self._tx, phys, params=dict(_PARAMS))
        self._func = isotp.TransportLayerLogic(lambda timeout: None, self._tx, func,
                                               params=dict(_PARAMS))
        self._next = 0  # the next step to send
        self._t = 0.0
        self._seen = [_Seen() for _ in self.steps]
        self.frames_by_message: dict[str, int] = {}
        """Frames sent, per message name (``UDS_PhysReq``, ``UDS_FuncReq``)."""

    def _rxfn(self, timeout: float) -> isotp.CanMessage | None:
        return self._rx.popleft() if self._rx else None

    def _tx(self, msg: isotp.CanMessage) -> None:
        name = "UDS_FuncReq" if msg.arbitration_id == self.ids.functional else "UDS_PhysReq"
        self.frames_by_message[name] = self.frames_by_message.get(name, 0) + 1
        self._out.append(can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data),
                                     is_extended_id=False, is_fd=False))

    @property
    def response_id(self) -> int:
        """The id of the ECU's response frames."""
        return self.ids.response

    @property
    def request_ids(self) -> frozenset[int]:
        """The ids the tester sends on."""
        return frozenset((self.ids.physical, self.ids.functional))

    def receive(self, msg: can.Message) -> bool:
        """Take a frame of the ECU; False when it is no response frame."""
        if self.xcp_ids is not None and not msg.is_extended_id \
                and msg.arbitration_id == self.xcp_ids[1]:
            data = bytes(msg.data)
            if data[:1] in (b"\xff", b"\xfe") and self._xcp_waiting:  # RES / ERR, not DAQ
                self._xcp_waiting = False
                current = self._next - 1
                self._seen[current].responses.append((self._t, data))
                if data[0] == 0xFE or not self._xcp_queue:
                    self._xcp_queue.clear()
                    self._seen[current].final = True
            return True
        if msg.is_extended_id or msg.arbitration_id != self.ids.response:
            return False
        self._rx.append(isotp.CanMessage(arbitration_id=msg.arbitration_id,
                                         data=bytes(msg.data), extended_id=False))
        return True

    @property
    def response_ids(self) -> frozenset[int]:
        """The ids of the ECU's frames the tester takes (UDS and XCP responses)."""
        return frozenset({self.ids.response, *((self.xcp_ids[1],) if self.xcp_ids else ())})

    def frames(self, t: float) -> list[can.Message]:
        """At tick time ``t`` (s): take in the responses, start what is due; the frames to send."""
        self._t = t
        if self._xcp_queue and not self._xcp_waiting:
            self._send_xcp(self._xcp_queue.pop(0))
        self._phys.process()
        while (data := self._phys.recv()) is not None:
            self._on_response(bytes(data), t)
        if self._next < len(self.steps):
            step = self.steps[self._next]
            before = self._seen[self._next - 1] if self._next else None
            if t >= step.at_s - 1e-9 and (before is None or before.final
                                          or t >= before.give_up_at() - 1e-9):
                self._seen[self._next].sent_at_s = t
                if step.xcp is not None:
                    self._xcp_queue = list(self._xcp_commands[self._next])
                    self._next += 1
                    self._send_xcp(self._xcp_queue.pop(0))
                else:
                    stack = self._func if step.functional else self._phys
                    stack.send(step.payload)
                    stack.process()
                    self._next += 1
        self._phys.process()
        out, self._out = self._out, []
        return out

    def _send_xcp(self, command: bytes) -> None:
        assert self.xcp_ids is not None
        self._xcp_waiting = True
        self.frames_by_message["XCP_Req"] = self.frames_by_message.get("XCP_Req", 0) + 1
        self._out.append(can.Message(arbitration_id=self.xcp_ids[0], is_extended_id=False,
                                     data=command.ljust(8, b"\x00"), is_fd=False))

    def _on_response(self, data: bytes, t: float) -> None:
        current = self._next - 1
        if current < 0:
            return
        seen = self._seen[current]
        seen.responses.append((t, data))
        if not (len(data) >= 3 and data[0] == 0x7F and data[2] == _PENDING):
            seen.final = True

    @property
    def done(self) -> bool:
        """Every step sent and answered finally."""
        return self._next == len(self.steps) and all(s.final for s in self._seen)

    def report(self) -> list[dict[str, Any]]:
        """Per step: when its request went out and the responses the tester reassembled."""
        return [{"at_s": step.at_s,
                 "request": step.xcp if step.xcp is not None else step.payload.hex(" "),
                 "sent_at_s": None if seen.sent_at_s is None else round(seen.sent_at_s, 9),
                 "responses": [{"t_s": round(t, 9), "data": d.hex(" ")}
                               for t, d in seen.responses]}
                for step, seen in zip(self.steps, self._seen, strict=True)]


def xcp_download(address: int, data: bytes) -> list[bytes]:
    """The XCP commands of a calibration write: CONNECT, SET_MTA, DOWNLOAD (≤ 6 bytes each).

    >>> [c.hex(" ") for c in xcp_download(0x10480, bytes(8))]
    ['ff 00', 'f6 00 00 00 80 04 01 00', 'f0 06 00 00 00 00 00 00', 'f0 02 00 00']
    """
    out = [b"\xff\x00", b"\xf6\x00\x00\x00" + address.to_bytes(4, "little")]
    for j in range(0, len(data), 6):
        chunk = data[j:j + 6]
        out.append(bytes([0xF0, len(chunk)]) + chunk)
    return out
