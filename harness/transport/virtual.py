"""The ``virtual[:<channel>]`` transport: python-can's in-process bus.

Both ends must live in one process: ``steer-sil run`` makes the plant, the ECU and
the recorder threads of the launcher.
"""

from __future__ import annotations

from typing import Any

import can

from steer_sil.harness.transport.spec import BusSpec, BusSpecError, Capabilities

__all__ = ["DEFAULT_VIRTUAL_CHANNEL", "VIRTUAL", "VirtualTransport"]

#: Channel name of ``virtual`` without an explicit channel.
DEFAULT_VIRTUAL_CHANNEL = "steer-sil"


class VirtualTransport:
    """``virtual[:<channel>]`` (see the module docstring)."""

    name = "virtual"
    form = "virtual[:<channel>]"
    help = f"'virtual[:<channel>]' (in-process only; default channel {DEFAULT_VIRTUAL_CHANNEL})"
    capabilities = Capabilities(
        own_echo=True, kernel_timestamps=False, fd=True, in_process=True,
        timestamps="python-can's virtual bus stamps a frame with time.time() when it is sent",
    )

    def parse(self, spec: str, rest: str | None) -> BusSpec:
        """``virtual[:<channel>]``: any non-empty channel name."""
        if rest == "":
            raise BusSpecError("empty virtual channel name")
        return BusSpec("virtual", DEFAULT_VIRTUAL_CHANNEL if rest is None else rest)

    def auto(self) -> BusSpec | None:
        """None: ``auto`` never picks an in-process bus."""
        return None

    def check(self, spec: BusSpec, **options: Any) -> None:
        """Always works."""

    def open(self, spec: BusSpec, *, receive_own_messages: bool, rcvbuf_bytes: int,
             batch: bool) -> can.BusABC:
        """python-can's virtual bus on the spec's channel."""
        return can.Bus(interface="virtual", channel=spec.channel,
                       receive_own_messages=receive_own_messages)

    def private(self, spec: BusSpec, port: int) -> BusSpec | None:
        """None: a run's threads are alone on their channel already."""
        return None

    def variant(self, spec: BusSpec, tag: str) -> BusSpec | None:
        """The channel ``<channel>-<tag>``: parallel variants in one process stay apart."""
        return BusSpec("virtual", f"{spec.channel}-{tag}")

    def shared(self, spec: BusSpec) -> bool:
        """False: each variant gets its own channel."""
        return False

    def log_channel(self, spec: BusSpec) -> str | None:
        """None: the logical channel."""
        return None


VIRTUAL = VirtualTransport()
