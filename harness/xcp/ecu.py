"""An ECU adapter with an XCP slave: the bundled ECUs, calibratable over CAN.

:class:`XcpEcu` wraps the system's ECU adapter
(:class:`~steer_sil.harness.systems.eps.ecu.EpsEcu` of ``eps`` and ``ebus`` with
:class:`~steer_sil.ecu.xcp_eps.EpsXcpImage`,
:class:`~steer_sil.harness.systems.tractor.ecu.AutosteerEcu` of ``tractor`` with
:class:`~steer_sil.ecu.xcp_tractor.TractorXcpImage`): it passes the inputs and
outputs through unchanged and runs each control cycle inside the slave's cycle
boundary (:meth:`~steer_sil.harness.xcp.can.XcpOnCan.cycle_boundary`):

1. the calibration writes since the last cycle are taken
   (:meth:`steer_sil.ecu.xcp_memory.ControllerImage.apply`),
2. the wrapped ECU runs its cycle,
3. its live values are published and the DAQ lists of the event channels due
   sample them; their frames wait in :attr:`XcpEcu.daq` until the node sends
   them (:meth:`XcpEcu.take_daq`).

So a command the master sends between two cycles takes effect at the next one,
and the DAQ samples are the values of the cycle that just ran, stamped with its
ECU time.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Mapping, Sequence
from typing import Any

import can

from steer_sil.ecu.uds import UdsServer
from steer_sil.ecu.xcp_eps import EpsXcpImage
from steer_sil.ecu.xcp_memory import ControllerImage
from steer_sil.ecu.xcp_tractor import TractorXcpImage
from steer_sil.harness.can.codec import Codec, Decoded
from steer_sil.harness.can.diag import xcp_ids
from steer_sil.harness.scenario.model import Scenario
from steer_sil.harness.systems.eps.ecu import EpsEcu
from steer_sil.harness.systems.tractor.ecu import AutosteerEcu
from steer_sil.harness.xcp.can import XcpCanSettings, XcpOnCan

__all__ = ["XcpEcu", "XcpUnavailableError", "xcp_for_steps", "xcp_image", "xcp_values"]


class XcpUnavailableError(ValueError):
    """The ECU has no XCP memory table (only the bundled ECUs have one)."""


def xcp_image(adapter: object) -> ControllerImage:
    """The XCP image of a bundled ECU adapter's controller.

    Raises
    ------
    XcpUnavailableError
        ``adapter`` is no bundled ECU (e.g. a user's ``[ecu] class``).
    """
    if isinstance(adapter, EpsEcu):
        return EpsXcpImage(adapter.controller)
    if isinstance(adapter, AutosteerEcu):
        return TractorXcpImage(adapter.controller)
    raise XcpUnavailableError(
        f"XCP is served by the bundled EPS, e-bus and tractor ECUs only, not by "
        f"{type(adapter).__module__}.{type(adapter).__qualname__}")


def xcp_for_steps(scen: Scenario, codec: Codec | None) -> XcpCanSettings | None:
    """The ECU's XCP slave for a scenario's ``[[diag]]`` XCP steps: on the matrix's
    ``XCP_Req``/``XCP_Resp`` ids, frames padded to 8 bytes; None without such steps
    (or without XCP frames in the matrix: then the steps fail)."""
    if codec is None or not any(s.xcp is not None for s in scen.diag):
        return None
    ids = xcp_ids(codec.frame_ids)
    if ids is None:
        return None
    return XcpCanSettings(request_id=ids[0], response_id=ids[1], pad=True)


def xcp_values(adapter: object) -> Callable[[str, float], tuple[int, bytes]]:
    """A calibration ``VALUE``'s A2L name and physical value → (address, bytes to write), in
    the memory table of ``adapter``'s controller (the table its A2L is made from).

    Raises
    ------
    XcpUnavailableError
        ``adapter`` is no bundled ECU; the returned function: ``name`` is no calibration
        ``VALUE`` of it (one line each).
    """
    image = xcp_image(adapter)

    def resolve(name: str, value: float) -> tuple[int, bytes]:
        try:
            var = image.memory[name]
        except KeyError:
            raise XcpUnavailableError(f"{name!r} is no variable of the ECU's A2L "
                                      "(steer-sil a2l)") from None
        if not var.calibration or var.count != 1:
            raise XcpUnavailableError(f"{name!r} is no calibration VALUE (a {var.kind})")
        return var.address, var.pack(value)

    return resolve


class XcpEcu:
    """An ECU adapter (``EcuAdapter``) around ``inner`` with an XCP slave on CAN.

    Parameters
    ----------
    inner : object
        The system's ECU adapter: an :class:`EpsEcu` (``eps``, ``ebus``) or an
        :class:`AutosteerEcu` (``tractor``).
    settings : XcpCanSettings, optional
        CAN ids and baud rate (default: 0x7B0 / 0x7B1, 500 kbit/s).

    Raises
    ------
    XcpUnavailableError
        ``inner`` is another ECU.
    """

    def __init__(self, inner: object, settings: XcpCanSettings | None = None) -> None:
        self.image = xcp_image(inner)
        assert isinstance(inner, (EpsEcu, AutosteerEcu))
        self.inner: EpsEcu | AutosteerEcu = inner
        self.binding = XcpOnCan(self.image.slave(), settings, apply=self.image.apply)
        self.inputs: tuple[str, ...] = tuple(inner.inputs)
        self.outputs: tuple[str, ...] = tuple(inner.outputs)
        self.period_s: float = inner.period_s
        self.daq: list[can.Message] = []
        """DAQ frames made by the cycles and not yet taken."""

    @property
    def settings(self) -> XcpCanSettings:
        """The CAN side of the slave."""
        return self.binding.settings

    def feed(self, decoded: Decoded, t: float) -> None:
        """One decoded input frame at ``t`` (s), to the wrapped ECU."""
        self.inner.feed(decoded, t)

    def invalid(self, name: str, t: float, reason: str) -> None:
        """An input frame that could not be decoded, to the wrapped ECU."""
        self.inner.invalid(name, t, reason)

    def cycle(self, t: float, due: Collection[str]) -> Sequence[object]:
        """One control cycle at ``t`` (s) inside the slave's cycle boundary."""
        with self.binding.cycle_boundary():
            out = self.inner.cycle(t, due)
            y = self.inner.last_output
            assert y is not None
            self.daq += self.binding.on_events(self.image.publish(y), t)
        return out

    # the wrapped ECU's UDS server (Diagnosable), so that a node with XCP serves UDS too
    def uds_server(self) -> UdsServer:
        """The wrapped ECU's new UDS server."""
        return self.inner.uds_server()

    def uds_dtc_word(self) -> int:
        """The wrapped ECU's DTC word after a cycle."""
        return self.inner.uds_dtc_word()

    def uds_values(self) -> Mapping[str, float]:
        """The wrapped ECU's live values after a cycle."""
        return self.inner.uds_values()

    def apply_calibration(self, name: str, value: float) -> None:
        """A value written by WriteDataByIdentifier, to the wrapped ECU."""
        self.inner.apply_calibration(name, value)

    def take_daq(self) -> list[can.Message]:
        """The DAQ frames made since the last call, oldest first."""
        out, self.daq = self.daq, []
        return out

    def on_frame(self, msg: can.Message, t: float) -> list[can.Message]:
        """A frame from the bus at ECU time ``t`` (s): the answer if it is an XCP command."""
        return self.binding.on_frame(msg, t)

    def stats(self) -> Mapping[str, Any]:
        """The wrapped ECU's statistics with the slave's counts under ``"xcp"``."""
        out = dict(self.inner.stats())
        s = self.binding.slave
        out["xcp"] = {**self.image.stats(), "commands": s.commands, "errors": s.errors,
                      "dtos": s.dtos}
        return out
