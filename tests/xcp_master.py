"""pyxcp as the tests' XCP master: its configuration, a DAQ collector, a download.

Imported by the XCP tests only (they skip without pyxcp).
"""

from __future__ import annotations

import logging
import threading
from typing import Any

from pyxcp.config import create_application_from_config
from pyxcp.daq_stim import DaqOnlinePolicy

WAIT_S = 60.0
"""Longest wait for pyxcp to have taken the DAQ packets sent (a loaded machine), s."""


def download(x: Any, address: int, data: bytes) -> None:
    """SET_MTA, then DOWNLOAD by 6 bytes, each answered before the next.

    (pyxcp 0.29's ``push`` sends every chunk but the last without waiting for its
    answer when the slave has no master block mode, and the answers left over
    are taken as the answers of the commands after it.)
    """
    x.setMta(address)
    for i in range(0, len(data), 6):
        x.download(data[i:i + 6])


def app(channel: str = "unused") -> Any:
    """A pyxcp application for XCP on CAN with the default ids (the bus is given to Master)."""
    app = create_application_from_config(
        {"Transport": {"CAN": {"interface": "virtual", "channel": channel,
                               "can_id_master": 0x7B0, "can_id_slave": 0x7B1}}},
        log_level=logging.WARNING)
    app.transport.layer = "CAN"
    app.transport.timeout = 10.0  # a loaded machine may answer late; nothing is timed
    return app


class Collect(DaqOnlinePolicy):  # type: ignore[misc]
    """Keeps every DAQ list sample pyxcp decodes."""

    def __init__(self, lists: list[Any], expect: int) -> None:
        super().__init__(lists, logger=logging.getLogger("test.xcp"))
        self.pid_off = False
        self.rows: list[tuple[int, int, list[Any]]] = []
        self.expect = expect
        self.done = threading.Event()

    def initialize(self) -> None:
        pass

    def finalize(self) -> None:
        pass

    def on_daq_list(self, daq_list: int, ts0: int, ts1: int, payload: list[Any]) -> None:
        self.rows.append((daq_list, ts1, list(payload)))
        if len(self.rows) >= self.expect:
            self.done.set()
