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

from collections.abc import Collection, Mapping, Sequence
from typing import Any

import can

from steer_sil.ecu.xcp_eps import EpsXcpImage
from steer_sil.ecu.xcp_memory import ControllerImage
from steer_sil.ecu.xcp_tractor import TractorXcpImage
from steer_sil.harness.can.codec import Decoded
from steer_sil.harness.systems.eps.ecu import EpsEcu
from steer_sil.harness.systems.tractor.ecu import AutosteerEcu
from steer_sil.harness.xcp.can import XcpCanSettings, XcpOnCan

__all__ = ["XcpEcu", "XcpUnavailableError", "xcp_image"]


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
