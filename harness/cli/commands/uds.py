"""``steer-sil uds ACTION``: a UDS tester (udsoncan on can-isotp) on any bus.

It talks to the ECU of a matrix's diagnostic ids (``--system``: a bundled
matrix; ``--dbc``: a DBC file with ``UDS_PhysReq``/``UDS_FuncReq``/``UDS_Resp``):
a running ``steer-sil run`` (lockstep or realtime; on ``udp_multicast`` give the
run's port, e.g. ``--bus udp_multicast:239.74.163.2:50123`` for both) or a user's
own ECU on the same ids. One request per call, each result one line on stdout:

=========================  ==================================================
action                     request
=========================  ==================================================
``read-dtc [--mask M]``    0x19 0x02 (default mask 0xFF), each DTC with its
                           status bits and the table's name
``clear [GROUP]``          0x14 (default 0xFFFFFF, all)
``read-did DID...``        0x22, raw bytes and, for the system's DIDs, the value
``write-did DID HEX``      0x2E after the extended session and security
``session N``              0x10
``security``               the extended session, then 0x27 seed and key
``reset``                  0x11 0x01
``routine RID [ACTION]``   0x31 (start, stop or result; the start after the
                           extended session and security)
``raw HEX``                any request; the response as hex
``describe``               no request: the diagnostic description of the
                           bundled ECUs as JSON (DTCs, DIDs, routines, ids)
=========================  ==================================================

Exit status 0 on a positive response, 1 on a negative one (``negative
response: ... NRC 0x33 SecurityAccessDenied``), 2 on a usage error or no
response within the timeout.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from typing import Any

import isotp
from udsoncan.client import Client
from udsoncan.connections import PythonIsoTpConnection
from udsoncan.exceptions import NegativeResponseException, TimeoutException
from udsoncan.Request import Request
from udsoncan.ResponseCode import ResponseCode
from udsoncan.services.ReadDataByIdentifier import ReadDataByIdentifier
from udsoncan.services.RoutineControl import RoutineControl
from udsoncan.services.WriteDataByIdentifier import WriteDataByIdentifier

from steer_sil.ecu.dtc import DataField, DtcTable, Status, dtc_code
from steer_sil.ecu.uds import P2_S, P2_STAR_S, security_key
from steer_sil.harness.can.database import CodecError, load_database
from steer_sil.harness.can.diag import DiagIds, diag_ids
from steer_sil.harness.cli.main import ConfigError
from steer_sil.harness.diag.doc import SYSTEMS, description
from steer_sil.harness.diag.endpoint import PADDING
from steer_sil.harness.transport import add_bus_argument, open_bus

__all__ = ["add_subparser", "run"]



def _int(text: str) -> int:
    try:
        return int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer (0x<hex> or decimal), "
                                         f"got {text!r}") from None


def _hex(text: str) -> bytes:
    try:
        return bytes.fromhex(text.replace(" ", "").removeprefix("0x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected hex bytes (e.g. 22F187), got {text!r}"
                                         ) from None


def add_subparser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``uds``."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "uds", help="a UDS tester on ISO-TP: read DTCs, clear, read/write DIDs, ...",
        description=__doc__.split("\n\n")[1].replace("``", "") if __doc__ else None)
    add_bus_argument(p)
    where = p.add_mutually_exclusive_group()
    where.add_argument("--system", default="eps", choices=sorted(("eps", "ebus", "tractor")),
                       help="the bundled matrix whose ECU to talk to (default eps)")
    where.add_argument("--dbc", default=None, metavar="DBC",
                       help="a DBC with UDS_PhysReq, UDS_FuncReq and UDS_Resp")
    p.add_argument("--functional", action="store_true",
                   help="send the request functionally addressed (single frames only)")
    p.add_argument("--timeout", type=float, default=1.0, metavar="S",
                   help="wait this long for a response, s (default 1; P2* after a 0x78)")
    sub = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    a = sub.add_parser("read-dtc", help="0x19 0x02: the DTCs whose status matches a mask")
    a.add_argument("--mask", type=_int, default=0xFF, help="status mask (default 0xFF)")
    a = sub.add_parser("clear", help="0x14: clear DTCs")
    a.add_argument("group", type=_int, nargs="?", default=0xFFFFFF,
                   help="a DTC or 0xFFFFFF (all, the default)")
    a = sub.add_parser("read-did", help="0x22: read data identifiers")
    a.add_argument("dids", type=_int, nargs="+", metavar="DID")
    a = sub.add_parser("write-did", help="0x2E: write a data identifier (unlocks first)")
    a.add_argument("did", type=_int, metavar="DID")
    a.add_argument("data", type=_hex, metavar="HEX")
    a = sub.add_parser("session", help="0x10: change the diagnostic session")
    a.add_argument("session", type=_int, metavar="N")
    sub.add_parser("security", help="extended session, then 0x27 seed and key")
    sub.add_parser("reset", help="0x11 0x01: hard reset")
    a = sub.add_parser("routine", help="0x31: start, stop or read a routine")
    a.add_argument("rid", type=_int, metavar="RID")
    a.add_argument("control", nargs="?", default="start", choices=("start", "stop", "result"))
    a = sub.add_parser("raw", help="any request, as hex")
    a.add_argument("request", type=_hex, metavar="HEX")
    sub.add_parser("describe", help="the bundled ECUs' diagnostic description as JSON (no bus)")
    p.set_defaults(func=run)
    return p


def _target(args: argparse.Namespace) -> tuple[DiagIds, str | None]:
    """The diagnostic ids and the bundled system (None for a DBC file)."""
    source = args.dbc or args.system
    try:  # the ids only: cantools' database, no compiled codec
        db = load_database(source)
    except (CodecError, FileNotFoundError) as e:
        raise ConfigError(f"--dbc {source}: {e}") from e
    ids = diag_ids({m.name: m.frame_id for m in db.messages})
    if ids is None:
        raise ConfigError(f"{source} has no UDS_PhysReq, UDS_FuncReq and UDS_Resp; "
                          "expected the diagnostic frames of docs/diagnostics.md")
    system = None if args.dbc else ("eps" if args.system == "ebus" else args.system)
    return ids, system


def _status_text(status: int) -> str:
    return " ".join(str(b.name) for b in Status if status & b) or "-"


def _did_text(did: int, data: bytes, fields: Sequence[DataField]) -> str:
    f = next((f for f in fields if f.did == did and f.size == len(data)), None)
    if f is not None:
        return f"{f.decode(data):g} ({f.name})"
    if data and all(32 <= c < 127 for c in data):
        return repr(data.decode("ascii"))
    return ""


def _did_values(payload: bytes, fields: Sequence[DataField]) -> list[str]:
    """``62 DID data ...`` split by the known sizes (a DID of no table takes the rest)."""
    out = []
    rest = payload[1:]
    while len(rest) >= 2:
        did = int.from_bytes(rest[:2], "big")
        f = next((f for f in fields if f.did == did), None)
        size = f.size if f is not None else len(rest) - 2
        data, rest = rest[2:2 + size], rest[2 + size:]
        out.append(f"0x{did:04X} = {data.hex().upper()} {_did_text(did, data, fields)}".rstrip())
    return out


def _unlock(client: Client) -> None:
    client.change_session(3)
    client.unlock_security_access(1)


def _request(client: Client, sid: Any, data: bytes, sub: int | None = None) -> bytes:
    response = client.send_request(Request(sid, subfunction=sub, data=data))
    return bytes(response.get_payload()) if response is not None else b""


def _serve(args: argparse.Namespace, client: Client, table: DtcTable | None,
           fields: Sequence[DataField]) -> list[str]:
    action = args.action
    if action == "read-dtc":
        r = client.get_dtc_by_status_mask(args.mask)
        assert r is not None
        names = {e.number: e.name for e in table.entries} if table is not None else {}
        return [f"{dtc_code(d.id)} 0x{d.id:06X} status 0x{d.status.get_byte_as_int():02X} "
                f"{_status_text(d.status.get_byte_as_int())} {names.get(d.id, '')}".rstrip()
                for d in r.service_data.dtcs] or ["no DTC matches"]
    if action == "clear":
        client.clear_dtc(args.group)
        return [f"cleared 0x{args.group:06X}"]
    if action == "read-did":  # one request per DID: an identification DID has no fixed size
        return [line for d in args.dids for line in _did_values(
            _request(client, ReadDataByIdentifier, d.to_bytes(2, "big")), fields)]
    if action == "write-did":
        _unlock(client)
        _request(client, WriteDataByIdentifier, args.did.to_bytes(2, "big") + args.data)
        return [f"0x{args.did:04X} written"]
    if action == "session":
        client.change_session(args.session)
        return [f"session 0x{args.session:02X}"]
    if action == "security":
        _unlock(client)
        return ["unlocked (level 1)"]
    if action == "reset":
        client.ecu_reset(1)
        return ["hard reset"]
    if action == "routine":
        control = {"start": 1, "stop": 2, "result": 3}[args.control]
        if control == 1:
            _unlock(client)
        payload = _request(client, RoutineControl, args.rid.to_bytes(2, "big"), control)
        return [f"routine 0x{args.rid:04X} {args.control}: {payload.hex().upper()}"]
    raw = bytes(args.request)
    if not raw:
        raise ConfigError("raw: expected at least the service id")
    client.conn.send(raw)
    try:
        answer: bytes | None = client.conn.wait_frame(timeout=args.timeout, exception=True)
    except TimeoutException:
        raise ConfigError(f"no response to {raw.hex().upper()} within {args.timeout:g} s"
                          ) from None
    if answer is None:
        raise ConfigError(f"no response to {raw.hex().upper()} within {args.timeout:g} s")
    return [bytes(answer).hex().upper()]


def run(args: argparse.Namespace) -> int:
    """Handler of ``uds``."""
    if args.action == "describe":
        print(json.dumps(description(), indent=1))
        return 0
    if not args.timeout > 0:
        raise ConfigError(f"--timeout must be > 0 s, got {args.timeout}")
    ids, system = _target(args)
    table, live, cal = SYSTEMS[system] if system is not None else (None, (), ())
    fields = [*live, *(c.field for c in cal)]
    txid = ids.functional if args.functional else ids.physical
    address = isotp.Address(isotp.AddressingMode.Normal_11bits, txid=txid, rxid=ids.response)
    config: dict[str, Any] = {
        "security_algo": lambda level, seed, params: security_key(
            int.from_bytes(seed, "big")).to_bytes(4, "big"),
        "p2_timeout": max(args.timeout, P2_S), "p2_star_timeout": P2_STAR_S,
        "request_timeout": max(args.timeout, P2_S) + P2_STAR_S,
        "exception_on_negative_response": True}
    bus = open_bus(args.bus)
    try:
        stack = isotp.CanStack(bus, address=address, params={"tx_padding": PADDING})
        with Client(PythonIsoTpConnection(stack), config=config) as client:  # type: ignore[arg-type]
            try:
                lines = _serve(args, client, table, fields)
            except NegativeResponseException as e:
                code = int(e.response.code or 0)
                service = e.response.service
                name = service.get_name() if service is not None else "?"
                print(f"negative response: {name} NRC 0x{code:02X} "
                      f"{ResponseCode.get_name(code)}", flush=True)
                return 1
            except TimeoutException as e:
                raise ConfigError(f"no response from the ECU ({e}); expected an ECU on "
                                  f"{args.bus} answering on 0x{ids.response:03X}") from None
    finally:
        bus.shutdown()
    for line in lines:
        print(line, flush=True)
    return 0
