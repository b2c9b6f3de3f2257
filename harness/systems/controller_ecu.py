"""The base of the bundled ECU adapters: a controller of :mod:`steer_sil.ecu` behind the ECU node.

The EPS (and e-bus) ECU and the autosteer ECU are the same adapter around different
control software: the control period is the cycle time of the command message, each
decoded input frame goes to one method of the controller (with its alive counter and
CRC verdict, which the controller supervises itself), a frame that cannot be decoded
is counted and reported to the controller, and ``ecu.json`` gets the controller's
statistics with those counts. A subclass names its messages, builds its controller,
lists which frame goes where (:meth:`ControllerEcu.routes`) and writes its cycle.

Diagnostics: a subclass that has a UDS server builds it with :meth:`uds_server`
(:func:`identity` gives its identification), says after each cycle what the
server gets (:meth:`uds_dtc_word`; the live values, :meth:`uds_values`, are asked
for only when needed) and puts a
written calibration value into its software (:meth:`apply_calibration`); the ECU
node serves it on ISO-TP (:mod:`steer_sil.harness.diag.endpoint`).
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Collection, Mapping, Sequence
from importlib import metadata
from typing import Any, Protocol, runtime_checkable

from steer_sil.ecu.uds import EcuIdentity, UdsServer
from steer_sil.harness.can.codec import Codec, Decoded

__all__ = ["ControllerEcu", "Diagnosable", "Route", "identity"]


@runtime_checkable
class Diagnosable(Protocol):
    """An ECU adapter with a UDS server (see the module docstring)."""

    def uds_server(self) -> UdsServer:
        """A new UDS server of this ECU (its DTC table, DIDs, identification)."""
        ...

    def uds_dtc_word(self) -> int:
        """After a cycle: the ECU's DTC word."""
        ...

    def uds_values(self) -> Mapping[str, float]:
        """After a cycle: the live values (names of the DID and snapshot tables)."""
        ...

    def apply_calibration(self, name: str, value: float) -> None:
        """Put a calibration value written by WriteDataByIdentifier into the software."""
        ...


def identity(system: str, calibration_name: str, calibration: object) -> EcuIdentity:
    """The identification DIDs of a bundled ECU.

    F187 ``SSIL-<SYSTEM>``, F189 the installed steer-sil version, F18C a fixed serial,
    F1A0 the calibration's name, F1A1 the CRC-32 of the calibration's ``repr`` (its
    every value).
    """
    try:
        version = metadata.version("steer-sil")
    except metadata.PackageNotFoundError:  # pragma: no cover - a checkout not installed
        version = "0.0.0"
    return EcuIdentity(spare_part=f"SSIL-{system.upper()}", software_version=version,
                       serial=f"SSIL{system.upper()[:6]:0>6}0001",
                       calibration_id=calibration_name,
                       calibration_crc=zlib.crc32(repr(calibration).encode()))

Route = tuple[type, Callable[[float, int, bool, Any], None]]
"""An input frame type and what takes it: ``(t, counter, crc_ok, frame)``."""


class ControllerEcu:
    """An ECU adapter (:class:`~steer_sil.harness.systems.base.EcuAdapter`) around a controller.

    Parameters
    ----------
    controller
        The control software: ``on_invalid_frame(name, t, reason)``, ``step(t)`` and
        ``stats().to_dict()``, and the input methods :meth:`routes` names.
    codec : Codec
        The system's codec (the cycle time of :attr:`command` is the control period).
    """

    inputs: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()
    command: str = ""
    """The command message; its cycle time is the control period."""

    def __init__(self, controller: Any, period_s: float) -> None:
        self.period_s = period_s
        self.controller = controller
        self.invalid_frames: dict[str, int] = {}
        self.last_input: dict[type, Any] = {}
        """The last decoded frame of each input type (the live values of diagnostics)."""
        self._routes = tuple(self.routes())

    @classmethod
    def period_of(cls, codec: Codec) -> float:
        """The control period of this ECU on ``codec``'s matrix, s."""
        return codec.cycle_time_s(cls.command)

    def routes(self) -> Sequence[Route]:
        """Which input frame type goes to which controller method (override)."""
        raise NotImplementedError

    def feed(self, decoded: Decoded, t: float) -> None:
        """One decoded input frame at time ``t`` (s)."""
        assert decoded.counter is not None and decoded.crc_ok is not None
        f = decoded.frame
        for frame_type, take in self._routes:
            if isinstance(f, frame_type):
                take(t, decoded.counter, decoded.crc_ok, f)
                self.last_input[frame_type] = f
                return

    def invalid(self, name: str, t: float, reason: str) -> None:
        """A frame of input ``name`` that could not be decoded (e.g. wrong length)."""
        self.invalid_frames[name] = self.invalid_frames.get(name, 0) + 1
        self.controller.on_invalid_frame(name, t, reason)

    def cycle(self, t: float, due: Collection[str]) -> Sequence[object]:
        """One control cycle at ``t`` (override)."""
        raise NotImplementedError

    def stats(self) -> Mapping[str, Any]:
        """Controller statistics for ``ecu.json``, with the frames that could not be decoded."""
        out = dict(self.controller.stats().to_dict())
        out["invalid_frames"] = dict(self.invalid_frames)
        return out
