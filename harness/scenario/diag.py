"""A scenario's ``[[diag]]`` steps: a tester's UDS request at a time, and what must come back.

A step (:class:`DiagStep`) is HIL-style: at ``at_s`` the run's tester sends one
UDS request (hex bytes or a named form, :func:`request_bytes`) to the ECU, and
the step's criterion ``diag_<i>`` judges the ECU's final response (a response
pending, 0x7F SID 0x78, is skipped): a positive response starting with
``response``, the negative response ``nrc``, or, for ReadDTCInformation, the
exact DTC set ``dtcs`` with the status bits ``status_mask`` set in each.

This module only parses and checks the table; the tester is
:mod:`steer_sil.harness.diag.tester`, the judgement
:mod:`steer_sil.harness.diag.steps`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from steer_sil.ecu.dtc import dtc_number
from steer_sil.harness.scenario.errors import ScenarioError

__all__ = ["NAMED_REQUESTS", "DiagStep", "dtc_of", "request_bytes"]

NAMED_REQUESTS = {
    "read_dtc": "read_dtc [MASK]: 19 02 MASK (default 0xFF)",
    "read_dtc_supported": "read_dtc_supported: 19 0A",
    "clear": "clear [GROUP]: 14 GROUP (default 0xFFFFFF, all)",
    "read_did": "read_did DID [DID ...]: 22 DID ...",
    "write_did": "write_did DID HEX: 2E DID HEX",
    "session": "session N: 10 N",
    "tester_present": "tester_present: 3E 00",
    "reset": "reset: 11 01 (hard reset)",
    "routine": "routine RID [start|stop|result]: 31 01|02|03 RID",
}
"""The named request forms of ``[[diag]] request``: name → its form and bytes."""


@dataclass(frozen=True, slots=True)
class DiagStep:
    """``[[diag]]``: one tester request at a time, and the response the ECU must give.

    The run's tester sends the request at ``at_s`` (in lockstep the plant node
    sends its ISO-TP frames in the segment of that tick, so the step is
    deterministic; in realtime at that time of the plant's clock), after the
    previous step's response; docs/diagnostics.md says how steps are judged
    (criterion ``diag_<i>``). Without ``response``, ``nrc`` and ``dtcs`` any
    positive response passes.

    Attributes
    ----------
    at_s : float
        When the request goes out, s of run time (simulated time in lockstep,
        the plant's clock in realtime), >= 0 and inside the run; required.
    request : str
        The UDS request (or give ``xcp``): hex bytes (``"19 02 08"``, ``"190208"``) or a named
        form: ``read_dtc [MASK]``, ``read_dtc_supported``, ``clear [GROUP]``,
        ``read_did DID...``, ``write_did DID HEX``, ``session N``,
        ``tester_present``, ``reset``, ``routine RID [start|stop|result]``
        (numbers in decimal or 0x hex).
    xcp : str or None
        Instead of ``request``, an XCP calibration write: ``download NAME VALUE``,
        the A2L name of a calibration ``VALUE`` (``steer-sil a2l``, docs/xcp.md) and
        its new physical value; the tester connects, sets the MTA to the value's
        address and downloads its bytes (at most 6 per ``DOWNLOAD``), one command
        per response. It passes when every command is answered positively (or
        with ``xcp_error``).
    xcp_error : int or None
        With ``xcp``: the download must be refused with this XCP error code (e.g.
        0x23 ERR_WRITE_PROTECTED).
    functional : bool
        Send it functionally addressed (``UDS_FuncReq``, a single frame of at
        most 7 bytes) instead of physically (``UDS_PhysReq``).
    response : str or None
        The final response must be positive and begin with these hex bytes
        (e.g. ``"54"``, ``"62 F1 87"``).
    nrc : int or None
        The final response must be negative (0x7F SID NRC) with this NRC (e.g.
        0x31 requestOutOfRange; 0x78 response pending never is final).
    dtcs : list of str or None
        For ReadDTCInformation 0x19 0x02 / 0x0A: exactly these DTCs must be
        listed, as codes (``"C0545-83"``) or numbers (``"0x454583"``); ``[]``:
        none.
    status_mask : int or None
        With ``dtcs``: each listed DTC's status byte has all these bits set
        (e.g. 0x08 confirmedDTC), 0..0xFF.
    description : str
        One line shown with the criterion.
    """

    at_s: float
    request: str = ""
    xcp: str | None = None
    xcp_error: int | None = None
    functional: bool = False
    response: str | None = None
    nrc: int | None = None
    dtcs: list[str] | None = None
    status_mask: int | None = None
    description: str = ""

    def __post_init__(self) -> None:
        if not self.at_s >= 0.0:
            raise ValueError(f"at_s must be >= 0 s, got {self.at_s!r}")
        if self.xcp is not None:
            self._check_xcp()
            return
        if self.xcp_error is not None:
            raise ValueError("xcp_error needs xcp")
        if not self.request:
            raise ValueError("give request (UDS) or xcp")
        payload = self.payload
        if self.functional and len(payload) > 7:
            raise ValueError(f"a functional request is one single frame (at most 7 bytes), "
                             f"got {len(payload)}")
        given = [k for k in ("response", "nrc", "dtcs") if getattr(self, k) is not None]
        if len(given) > 1:
            raise ValueError(f"give one of response, nrc, dtcs, got {', '.join(given)}")
        if self.response is not None:
            _hex(self.response, "response")
        if self.nrc is not None and not 0x10 <= self.nrc <= 0xFF:
            raise ValueError(f"nrc must be a negative response code 0x10..0xFF, got {self.nrc!r}")
        if self.dtcs is not None:
            if payload[:1] != b"\x19" or payload[1:2] not in (b"\x02", b"\x0a"):
                raise ValueError("dtcs needs a ReadDTCInformation 0x19 0x02 or 0x0A request "
                                 f"(read_dtc, read_dtc_supported), got {payload.hex(' ')}")
            self.expected_dtcs  # noqa: B018 - checks every DTC
        if self.status_mask is not None:
            if self.dtcs is None:
                raise ValueError("status_mask needs dtcs")
            if not 0 <= self.status_mask <= 0xFF:
                raise ValueError(f"status_mask must be 0..0xFF, got {self.status_mask!r}")

    def _check_xcp(self) -> None:
        if self.request:
            raise ValueError("give one of request, xcp")
        extra = [k for k in ("response", "nrc", "dtcs", "status_mask") if getattr(self, k)
                 is not None]
        if extra or self.functional:
            raise ValueError(f"an xcp step takes xcp_error only, got "
                             f"{', '.join(extra or ['functional'])}")
        self.xcp_download  # noqa: B018 - checks the form
        if self.xcp_error is not None and not 0 <= self.xcp_error <= 0xFF:
            raise ValueError(f"xcp_error must be 0..0xFF, got {self.xcp_error!r}")

    @property
    def xcp_download(self) -> tuple[str, float]:
        """``xcp``'s (A2L name, physical value)."""
        words = (self.xcp or "").split()
        if len(words) != 3 or words[0] != "download":
            raise ValueError(f"xcp must be 'download NAME VALUE', got {self.xcp!r}")
        try:
            value = float(words[2])
        except ValueError:
            raise ValueError(f"xcp: VALUE must be a number, got {words[2]!r}") from None
        if value != value or value in (float("inf"), float("-inf")):
            raise ValueError(f"xcp: VALUE must be finite, got {words[2]!r}")
        return words[1], value

    @property
    def payload(self) -> bytes:
        """The request's bytes (:func:`request_bytes` of ``request``)."""
        return request_bytes(self.request)

    @property
    def expected_dtcs(self) -> tuple[int, ...] | None:
        """``dtcs`` as 3-byte numbers, sorted; None without ``dtcs``."""
        return None if self.dtcs is None else tuple(sorted(dtc_of(d) for d in self.dtcs))

    @property
    def expects(self) -> str:
        """What the step expects, in words."""
        if self.xcp is not None:
            return ("every command answered positively" if self.xcp_error is None
                    else f"XCP error 0x{self.xcp_error:02X}")
        if self.nrc is not None:
            return f"NRC 0x{self.nrc:02X}"
        if self.dtcs is not None:
            names = ", ".join(self.dtcs) if self.dtcs else "no DTC"
            mask = f" with status bits 0x{self.status_mask:02X}" if self.status_mask else ""
            return f"{names}{mask}"
        if self.response is not None:
            return f"positive response {_hex(self.response, 'response').hex(' ').upper()}…"
        return "a positive response"


def _hex(text: str, what: str) -> bytes:
    digits = text.replace(" ", "").replace("_", "")
    if digits.lower().startswith("0x"):
        digits = digits[2:]
    try:
        data = bytes.fromhex(digits)
    except ValueError:
        raise ValueError(f"{what} must be hex bytes, got {text!r}") from None
    if not data:
        raise ValueError(f"{what} must not be empty")
    return data


def _number(text: str, what: str, limit: int) -> int:
    try:
        value = int(text, 0)
    except ValueError:
        raise ValueError(f"{what} must be a number, got {text!r}") from None
    if not 0 <= value <= limit:
        raise ValueError(f"{what} must be 0..0x{limit:X}, got {text!r}")
    return value


def request_bytes(text: str) -> bytes:
    """The bytes of a ``[[diag]] request``: hex, or a named form (:data:`NAMED_REQUESTS`).

    Examples
    --------
    >>> request_bytes("read_dtc 0x08").hex(" ")
    '19 02 08'
    >>> request_bytes("clear").hex(" ")
    '14 ff ff ff'
    >>> request_bytes("22 F1 87").hex(" ")
    '22 f1 87'
    """
    words = text.split()
    if not words:
        raise ValueError("request must not be empty")
    name, args = words[0].lower(), words[1:]
    if name not in NAMED_REQUESTS:
        data = _hex(text, "request")
        if len(data) > 4095:
            raise ValueError(f"request must be at most 4095 bytes, got {len(data)}")
        return data

    def arity(low: int, high: int) -> None:
        if not low <= len(args) <= high:
            raise ValueError(f"request {text!r}: expected {NAMED_REQUESTS[name]}")

    if name == "read_dtc":
        arity(0, 1)
        return bytes([0x19, 0x02, _number(args[0], "read_dtc MASK", 0xFF) if args else 0xFF])
    if name == "read_dtc_supported":
        arity(0, 0)
        return b"\x19\x0a"
    if name == "clear":
        arity(0, 1)
        group = _number(args[0], "clear GROUP", 0xFFFFFF) if args else 0xFFFFFF
        return b"\x14" + group.to_bytes(3, "big")
    if name == "read_did":
        arity(1, 64)
        return b"\x22" + b"".join(_number(a, "read_did DID", 0xFFFF).to_bytes(2, "big")
                                  for a in args)
    if name == "write_did":
        arity(2, 2)
        return (b"\x2e" + _number(args[0], "write_did DID", 0xFFFF).to_bytes(2, "big")
                + _hex(args[1], "write_did HEX"))
    if name == "session":
        arity(1, 1)
        return bytes([0x10, _number(args[0], "session N", 0xFF)])
    if name == "tester_present":
        arity(0, 0)
        return b"\x3e\x00"
    if name == "reset":
        arity(0, 0)
        return b"\x11\x01"
    arity(1, 2)  # routine
    action = {"start": 1, "stop": 2, "result": 3}.get(args[1] if len(args) > 1 else "start")
    if action is None:
        raise ValueError(f"request {text!r}: expected {NAMED_REQUESTS['routine']}")
    return bytes([0x31, action]) + _number(args[0], "routine RID", 0xFFFF).to_bytes(2, "big")


def dtc_of(text: str) -> int:
    """A DTC of ``[[diag]] dtcs``: a code (``"C0545-83"``) or a number (``"0x454583"``).

    >>> hex(dtc_of("C0545-83")), hex(dtc_of("0x454583"))
    ('0x454583', '0x454583')
    """
    if not isinstance(text, str):
        raise ValueError(f"dtcs must be strings (codes or numbers), got {text!r}")
    try:
        return _number(text, "a DTC", 0xFFFFFF) if text[:2].lower() == "0x" \
            else dtc_number(text)
    except ValueError as e:
        raise ValueError(f"dtcs: {text!r} is no DTC code (C0545-83) or number (0x454583): "
                         f"{e}") from None


def parse_steps(raw: Any, src: str, duration_s: float,
                build: Any) -> tuple[DiagStep, ...]:
    """The ``[[diag]]`` entries, each built strictly (``diag.N.key`` in errors).

    ``build`` is the loader's strict table builder
    (:func:`steer_sil.harness.scenario.model.build_table`).
    """
    if not isinstance(raw, Sequence) or isinstance(raw, (str, Mapping)):
        raise ScenarioError(f"{src}: [[diag]] must be an array of tables, got {raw!r}")
    steps: list[DiagStep] = []
    for i, table in enumerate(raw):
        where = f"diag.{i}"
        if not isinstance(table, Mapping):
            raise ScenarioError(f"{src}: {where} must be a table, got {table!r}")
        for key in ("at_s",):
            if key not in table:
                raise ScenarioError(f"{src}: missing key {where}.{key}")
        step: DiagStep = build(DiagStep, table, where, src)
        if step.at_s >= duration_s:
            raise ScenarioError(f"{src}: {where}.at_s must be inside the run "
                                f"[0, {duration_s:g}) s, got {step.at_s!r}")
        if steps and step.at_s < steps[-1].at_s:
            raise ScenarioError(f"{src}: {where}.at_s {step.at_s:g} s is before the step "
                                f"before it ({steps[-1].at_s:g} s); give the steps in order")
        steps.append(step)
    return tuple(steps)
