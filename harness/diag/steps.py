"""The judgement of a scenario's ``[[diag]]`` steps from the run's bus log: criteria ``diag_<i>``.

The log is read on its own terms: the diagnostic frames (``UDS_*``) are
reassembled here (ISO 15765-2 single, first and consecutive frames; flow
controls skipped), independently of the tester and of the ECU's transport,
and the i-th request reassembled on ``UDS_PhysReq``/``UDS_FuncReq`` is step
i's. Its response is the first final response to its service (a positive
response of SID + 0x40, or 0x7F SID NRC; a response pending, NRC 0x78, is not
final) that the log holds after that request and before the next one. The
same judgement serves both time modes: in lockstep the log places each frame at
its tick, in realtime at its receive time.

An XCP step's commands are the ``XCP_Req`` frames from its ``CONNECT`` (the i-th
``CONNECT`` of the log opens the i-th XCP step) to the next one; each command's
answer is the next response or error packet (PID 0xFF, 0xFE) on ``XCP_Resp``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import can

from steer_sil.ecu.dtc import dtc_code
from steer_sil.harness.can.diag import DiagIds
from steer_sil.harness.scenario.diag import DiagStep
from steer_sil.harness.systems.base import Criterion

__all__ = ["Transfer", "judge_steps", "reassemble", "xcp_exchanges"]


@dataclass(frozen=True, slots=True)
class Transfer:
    """One reassembled ISO-TP message of the log.

    Attributes
    ----------
    position : int
        Index (in the log) of its last frame.
    t_s : float
        Time stamp of its last frame, s.
    request : bool
        A tester's request (else the ECU's response).
    data : bytes
        The UDS message.
    """

    position: int
    t_s: float
    request: bool
    data: bytes


class _Reassembly:
    """ISO-TP reception on one id (no flow control of its own: the log only listens)."""

    def __init__(self) -> None:
        self.buffer = bytearray()
        self.size = 0
        self.seq = 0

    def frame(self, data: bytes) -> bytes | None:
        if not data:
            return None
        kind = data[0] >> 4
        if kind == 0:  # single frame (classic CAN: length in the low nibble)
            n = data[0] & 0x0F
            self.size = 0
            return bytes(data[1:1 + n]) if 0 < n <= len(data) - 1 else None
        if kind == 1 and len(data) >= 2:  # first frame
            self.size = ((data[0] & 0x0F) << 8) | data[1]
            self.buffer = bytearray(data[2:8])
            self.seq = 1
            return None
        if kind == 2 and self.size:  # consecutive frame
            if data[0] & 0x0F != self.seq & 0x0F:
                self.size = 0  # out of sequence: the transfer is broken
                return None
            self.seq += 1
            self.buffer += data[1:8]
            if len(self.buffer) >= self.size:
                out, self.size = bytes(self.buffer[:self.size]), 0
                return out
        return None  # a flow control, or a frame of no transfer


def reassemble(frames: Iterable[can.Message], ids: DiagIds) -> list[Transfer]:
    """The UDS messages of a log's diagnostic frames, in log order."""
    rx = {ids.physical: _Reassembly(), ids.functional: _Reassembly(), ids.response: _Reassembly()}
    out: list[Transfer] = []
    for i, msg in enumerate(frames):
        if msg.is_extended_id or msg.arbitration_id not in rx:
            continue
        data = rx[msg.arbitration_id].frame(bytes(msg.data))
        if data is not None:
            out.append(Transfer(i, float(msg.timestamp), msg.arbitration_id != ids.response,
                                data))
    return out


def _pending(data: bytes) -> bool:
    return len(data) >= 3 and data[0] == 0x7F and data[2] == 0x78


def _dtc_list(data: bytes) -> list[tuple[int, int]] | None:
    """(DTC, status) of a 0x59 0x02 / 0x0A response, None if it is none."""
    if len(data) < 3 or data[0] != 0x59 or data[1] not in (0x02, 0x0A):
        return None
    body = data[3:]
    if len(body) % 4:
        return None
    return [(int.from_bytes(body[j:j + 3], "big"), body[j + 3]) for j in range(0, len(body), 4)]


def _verdict(step: DiagStep, response: bytes | None) -> tuple[bool, str]:
    """Whether ``response`` is what ``step`` expects, and what it was in words."""
    if response is None:
        return False, "no response"
    text = response.hex(" ").upper()
    negative = len(response) >= 3 and response[0] == 0x7F
    if step.nrc is not None:
        return negative and response[2] == step.nrc, text
    if negative:
        return False, f"{text} (NRC 0x{response[2]:02X})"
    if step.dtcs is not None:
        found = _dtc_list(response)
        if found is None:
            return False, f"{text} (no DTC list)"
        listed = ", ".join(f"{dtc_code(n)} 0x{s:02X}" for n, s in found) or "no DTC"
        mask = step.status_mask or 0
        ok = (tuple(sorted(n for n, _ in found)) == step.expected_dtcs
              and all(s & mask == mask for _, s in found))
        return ok, listed
    sid_ok = response[:1] == bytes([step.payload[0] + 0x40])
    if step.response is not None:
        want = bytes.fromhex(step.response.replace(" ", "").replace("_", "").removeprefix("0x"))
        return response.startswith(want), text
    return sid_ok, text


def xcp_exchanges(frames: Sequence[can.Message],
                  ids: tuple[int, int]) -> list[list[tuple[bytes, bytes | None]]]:
    """The log's XCP commands grouped from each ``CONNECT``, each with its answer (or None)."""
    groups: list[list[tuple[bytes, bytes | None]]] = []
    pending: list[tuple[int, int]] = []  # (group, index) of the commands not answered yet
    for msg in frames:
        if msg.is_extended_id:
            continue
        data = bytes(msg.data)
        if msg.arbitration_id == ids[0] and data:
            if data[0] == 0xFF:
                groups.append([])
            if groups:
                groups[-1].append((data, None))
                pending.append((len(groups) - 1, len(groups[-1]) - 1))
        elif msg.arbitration_id == ids[1] and data[:1] in (b"\xff", b"\xfe") and pending:
            g, j = pending.pop(0)
            groups[g][j] = (groups[g][j][0], data)
    return groups


def _judge_xcp(i: int, step: DiagStep, desc: str,
               group: list[tuple[bytes, bytes | None]] | None) -> Criterion:
    if group is None:
        return Criterion(f"diag_{i}", desc, None, step.expects, False,
                         note="the XCP commands are not in bus.log")
    words = [f"{c[0]:02X}→" + ("none" if r is None else r[:2].hex(" ").upper())
             for c, r in group]
    answers = [r for _, r in group]
    if step.xcp_error is None:
        passed = bool(answers) and all(r is not None and r[0] == 0xFF for r in answers)
    else:
        last = answers[-1] if answers else None
        passed = last is not None and last[:2] == bytes([0xFE, step.xcp_error])
    return Criterion(f"diag_{i}", desc, ", ".join(words), step.expects, passed,
                     note=f"{len(group)} commands")


def judge_steps(steps: Sequence[DiagStep], frames: Iterable[can.Message],
                ids: DiagIds | None, xcp: tuple[int, int] | None = None) -> list[Criterion]:
    """The criteria ``diag_<i>`` of ``steps`` from the frames of a run's log, in log order.

    Parameters
    ----------
    steps : sequence of DiagStep
        The scenario's steps.
    frames : iterable of can.Message
        The run's bus log.
    ids : DiagIds or None
        The matrix's diagnostic ids (None: it has none, every step fails).
    xcp : (int, int) or None
        The matrix's XCP request and response ids (None: XCP steps fail).
    """
    if not steps:
        return []
    log = list(frames)
    transfers = reassemble(log, ids) if ids is not None else []
    requests = [k for k, tr in enumerate(transfers) if tr.request]
    groups = xcp_exchanges(log, xcp) if xcp is not None else []
    out: list[Criterion] = []
    n_uds = n_xcp = 0
    for i, step in enumerate(steps):
        what = step.xcp if step.xcp is not None else step.payload.hex(" ").upper()
        desc = (f"{step.description}: " if step.description else "") + (
            f"at {step.at_s:g} s, {what} → {step.expects}")
        if step.xcp is not None:
            out.append(_judge_xcp(i, step, desc, groups[n_xcp] if n_xcp < len(groups)
                                  else None))
            n_xcp += 1
            continue
        u, n_uds = n_uds, n_uds + 1
        if ids is None:
            out.append(Criterion(f"diag_{i}", desc, None, step.expects, False,
                                 note="the system's matrix has no diagnostic frames"))
            continue
        if u >= len(requests):
            out.append(Criterion(f"diag_{i}", desc, None, step.expects, False,
                                 note="the request is not in bus.log"))
            continue
        k = requests[u]
        request = transfers[k]
        if request.data != step.payload:
            out.append(Criterion(f"diag_{i}", desc, request.data.hex(" ").upper(),
                                 step.expects, False,
                                 note="the log's request of this step is another one "
                                      "(another tester on the bus?)"))
            continue
        end = requests[u + 1] if u + 1 < len(requests) else len(transfers)
        sid = step.payload[0]
        response = next((tr for tr in transfers[k + 1:end]
                         if not tr.request and not _pending(tr.data)
                         and (tr.data[:1] == bytes([(sid + 0x40) & 0xFF])
                              or tr.data[:2] == bytes([0x7F, sid]))), None)
        passed, what = _verdict(step, response.data if response is not None else None)
        note = (f"request at {request.t_s:.3f} s, response at {response.t_s:.3f} s"
                if response is not None else f"request at {request.t_s:.3f} s")
        out.append(Criterion(f"diag_{i}", desc, what, step.expects, passed, note=note))
    return out
