"""A udsoncan tester of a bundled ECU on a python-can bus: the client the ``sil`` fixture gives.

:func:`uds_client` opens udsoncan's ``Client`` on can-isotp's ``CanStack`` with
the ids of a bundled matrix, frames padded with 0xCC, the ECU's P2/P2* timing,
the security algorithm of docs/diagnostics.md, and a codec for every DID the ECU
serves: the identification DIDs as text (any length), the live and calibration
DIDs as their physical values (N·m, km/h, deg, ... as docs/diagnostics.md lists
them; e.g. ``client.read_data_by_identifier(0xDD02)`` gives the hand torque in
N·m).
"""

from __future__ import annotations

from typing import Any

import can
import isotp
import udsoncan
from udsoncan.client import Client
from udsoncan.connections import PythonIsoTpConnection

from steer_sil.ecu.dtc import DataField
from steer_sil.ecu.uds import P2_S, P2_STAR_S, security_key
from steer_sil.harness.can.diag import DiagIds
from steer_sil.harness.diag.doc import SYSTEMS
from steer_sil.harness.diag.endpoint import PADDING

__all__ = ["TEXT_DIDS", "client_config", "uds_client"]

TEXT_DIDS = (0xF187, 0xF189, 0xF18C, 0xF1A0)
"""The identification DIDs read as text."""


class _Text(udsoncan.DidCodec):
    """ASCII of any length (the whole rest of a single-DID response)."""

    def encode(self, *values: Any) -> bytes:
        return str(values[0]).encode("ascii")

    def decode(self, payload: bytes) -> Any:
        return payload.decode("ascii", errors="replace").rstrip("\x00 ")

    def __len__(self) -> int:
        raise udsoncan.DidCodec.ReadAllRemainingData


class _Scaled(udsoncan.DidCodec):
    """A :class:`~steer_sil.ecu.dtc.DataField`: its physical value."""

    def __init__(self, data_field: DataField) -> None:
        self.field = data_field

    def encode(self, *values: Any) -> bytes:
        return self.field.encode(float(values[0]))

    def decode(self, payload: bytes) -> Any:
        return self.field.decode(payload)

    def __len__(self) -> int:
        return self.field.size


class _Raw(udsoncan.DidCodec):
    """Bytes of a fixed length, as an unsigned big-endian integer."""

    def __init__(self, size: int) -> None:
        self.size = size

    def encode(self, *values: Any) -> bytes:
        return int(values[0]).to_bytes(self.size, "big")

    def decode(self, payload: bytes) -> Any:
        return int.from_bytes(payload, "big")

    def __len__(self) -> int:
        return self.size


def client_config(system: str, *, p2_s: float = 1.0) -> dict[str, Any]:
    """udsoncan's client configuration for the bundled ECU of ``system`` (``eps``, ``ebus``,
    ``tractor``).

    Parameters
    ----------
    system : str
        The system whose ECU is tested (``ebus`` has the ``eps`` ECU).
    p2_s : float
        The client's P2 timeout, s (the server's P2 is 50 ms; a run on a busy host
        or in lockstep behind a slow plant may answer later).
    """
    _, live, cal = SYSTEMS["eps" if system == "ebus" else system]
    dids: dict[int, Any] = {d: _Text() for d in TEXT_DIDS}
    dids[0xF186] = _Raw(1)
    dids[0xF1A1] = _Raw(4)
    for f in (*live, *(c.field for c in cal)):
        dids[f.did] = _Scaled(f)
    return {
        "data_identifiers": dids,
        "security_algo": lambda level, seed, params: security_key(
            int.from_bytes(seed, "big")).to_bytes(4, "big"),
        "p2_timeout": max(p2_s, P2_S), "p2_star_timeout": P2_STAR_S,
        "request_timeout": max(p2_s, P2_S) + P2_STAR_S,
        "exception_on_negative_response": True,
        "extended_data_size": 1,
    }


def uds_client(bus: can.BusABC, ids: DiagIds, system: str, *, functional: bool = False,
               p2_s: float = 1.0) -> Client:
    """A udsoncan ``Client`` (not opened: use it as a context manager) on ``bus``.

    Parameters
    ----------
    bus : can.BusABC
        The bus the ECU is on (not closed here).
    ids : DiagIds
        The matrix's diagnostic ids.
    system : str
        The system of the ECU (its DIDs, :func:`client_config`).
    functional : bool
        Send on the functional request id.
    p2_s : float
        The client's P2 timeout, s.
    """
    txid = ids.functional if functional else ids.physical
    address = isotp.Address(isotp.AddressingMode.Normal_11bits, txid=txid, rxid=ids.response)
    stack = isotp.CanStack(bus, address=address, params={"tx_padding": PADDING})
    return Client(PythonIsoTpConnection(stack), config=client_config(system, p2_s=p2_s))  # type: ignore[arg-type]
