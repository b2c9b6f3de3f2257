"""pyxcp as the master of the EPS ECU's XCP slave on python-can's ``virtual`` bus.

One process: the slave serves commands in a thread (:class:`XcpServer`), the ECU's
cycles run in the test's thread on simulated time (1 ms a cycle, as fast as the
machine goes), and pyxcp's master runs its own listener thread. Nothing is judged
on the wall clock: the waits are for pyxcp to have taken what the slave sent, with
a generous bound for a loaded machine.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import can
import pytest

pytest.importorskip("pyxcp")

from helpers import bundled_codec
from pyxcp.daq_stim import DaqList
from pyxcp.master import Master
from xcp_master import WAIT_S, Collect, app, download

from steer_sil.ecu.calibration import load_calibration
from steer_sil.harness.can.codec import Codec
from steer_sil.harness.nodes.ecu import EcuCore
from steer_sil.harness.systems.eps.ecu import EpsEcu
from steer_sil.harness.systems.eps.frames import EcuStatus
from steer_sil.harness.xcp.can import XcpServer
from steer_sil.harness.xcp.ecu import XcpEcu


@dataclass
class _Rig:
    """An EPS ECU with XCP, its cycle loop on simulated time, and a bus listener."""

    ecu: XcpEcu
    core: EcuCore
    codec: Codec
    ecu_bus: can.BusABC
    tap: can.BusABC
    k: int = 0
    motor_torque_ref: list[tuple[float, float]] = field(default_factory=list)
    published: list[tuple[float, float, float]] = field(default_factory=list)

    @property
    def t(self) -> float:
        return self.k * 1e-3

    def run(self, cycles: int, hand_torque_Nm: float = 2.0) -> None:
        """``cycles`` control cycles: inputs to the controller, frames onto the bus."""
        c = self.ecu.inner.controller
        for _ in range(cycles):
            k, t = self.k, self.t
            c.on_hand_torque(t, k % 16, True, hand_torque_Nm, 0)
            c.on_rotor(t, k % 16, True, 0.0, 0.0, 1)
            if k % 10 == 0:
                c.on_vehicle(t, (k // 10) % 16, True, 0.0, 0.0)
                c.on_inverter_status(t, (k // 10) % 16, True, 0.0, 0.0, 12.0, 1, 0)
            for m in self.core.cycle(t, self.core.due_at_tick(k)):
                self.ecu_bus.send(m)
            if k % 10 == 0:
                mem = self.ecu.image.memory
                self.published.append((t, mem.measurement("HandTorque"),
                                       mem.measurement("MotorTorqueRef")))
            for m in self.ecu.take_daq():
                self.ecu_bus.send(m)
            self.k += 1
        self._drain()

    def _drain(self) -> None:
        while (m := self.tap.recv(0)) is not None:
            if m.arbitration_id == self.codec.frame_id("ECU_Status"):
                f = self.codec.decode(m).frame
                assert isinstance(f, EcuStatus)
                self.motor_torque_ref.append((m.timestamp, f.motor_torque_ref_Nm))


@contextmanager
def _rig(channel: str) -> Iterator[tuple[_Rig, can.BusABC]]:
    codec = bundled_codec("eps")
    ecu = XcpEcu(EpsEcu(load_calibration("eps"), codec))
    core = EcuCore(ecu, codec)
    buses = [can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
             for _ in range(4)]
    ecu_bus, xcp_bus, master_bus, tap = buses
    rig = _Rig(ecu, core, codec, ecu_bus, tap)
    try:
        with XcpServer(xcp_bus, ecu.binding, lambda: rig.t):
            yield rig, master_bus
    finally:
        for b in buses:
            b.shutdown()


def test_pyxcp_connects_reads_the_id_and_uploads_and_downloads_a_value() -> None:
    with _rig("xcp-updown") as (rig, bus), Master("can", config=app(),
                                                  transport_layer_interface=bus) as x:
        res = x.connect()
        assert res.resource.calpag and res.resource.daq and res.maxCto == 8
        assert x.slaveProperties.optionalCommMode
        x.getCommModeInfo()
        assert x.identifier(1) == "steer_sil_eps"
        assert x.getStatus().sessionStatus.daqRunning is False
        v = rig.ecu.image.memory["Safety_MaxMotorTorque"]
        x.setMta(v.address)
        assert struct.unpack("<d", x.fetch(8))[0] == 4.2
        download(x, v.address, struct.pack("<d", 1.5))
        assert x.shortUpload(4, v.address)[:4] == struct.pack("<d", 1.5)[:4]
        x.setMta(v.address)
        assert struct.unpack("<d", x.fetch(8))[0] == 1.5
        assert x.getCalPage(0x01, 0) == 0  # the ECU on the working page
        x.setCalPage(0x02, 0, 1)  # the master on the reference page
        x.setMta(v.address)
        assert struct.unpack("<d", x.fetch(8))[0] == 4.2
        x.setCalPage(0x02, 0, 0)
        rig.run(1)  # the cycle boundary takes the write
        assert rig.ecu.inner.controller.cal.safety.max_motor_torque_Nm == 1.5
        x.disconnect()


def _daq_list(rig: _Rig) -> Any:
    mem = rig.ecu.image.memory
    meas = [(n, mem[n].address, 0, t) for n, t in (
        ("HandTorque", "F32"), ("MotorTorqueRef", "F32"), ("EcuState", "U8"), ("Dtc", "U32"))]
    return DaqList(name="eps_10ms", event_num=1, stim=False, enable_timestamps=True,
                   measurements=meas, priority=0, prescaler=1)


def test_pyxcp_daq_list_at_10ms_for_1s_loses_no_odt() -> None:
    with _rig("xcp-daq") as (rig, bus):
        lst = _daq_list(rig)
        policy = Collect([lst], expect=100)
        with Master("can", config=app(), policy=policy, transport_layer_interface=bus) as x:
            x.connect()
            x.getCommModeInfo()
            policy.setup()
            policy.start()
            rig.run(1000)  # 1 s of ECU time: 100 events of the 10 ms channel
            assert policy.done.wait(WAIT_S), f"{len(policy.rows)} of 100 samples"
            policy.stop()
            x.disconnect()
    assert rig.ecu.binding.slave.dtos == 100 * len(lst.measurements_opt)  # ODTs per sample
    stamps = [ts for _, ts, _ in policy.rows]
    assert stamps == [10_000_000 * i for i in range(100)]  # ns: no sample lost or repeated
    names = [h[0] for h in lst.headers]
    got = [dict(zip(names, p)) for _, _, p in policy.rows]
    assert [(g["HandTorque"], g["MotorTorqueRef"]) for g in got] == [
        (pytest.approx(h), pytest.approx(m)) for _, h, m in rig.published]
    assert {g["EcuState"] for g in got} >= {1, 2}  # FLUX_BUILD, then ASSIST


def test_a_calibration_write_by_pyxcp_changes_the_commands_on_the_bus() -> None:
    with _rig("xcp-cal") as (rig, bus), Master("can", config=app(),
                                               transport_layer_interface=bus) as x:
        x.connect()
        rig.run(1000)  # flux built, assist ramped up
        before = rig.motor_torque_ref[-1][1]
        assert before > 1.0
        v = rig.ecu.image.memory["Safety_MaxMotorTorque"]
        download(x, v.address, struct.pack("<d", 0.5))
        n = len(rig.motor_torque_ref)
        rig.run(100)
        after = [m for _, m in rig.motor_torque_ref[n:]]
        assert after[-1] == pytest.approx(0.5, abs=0.01)
        assert max(after[-5:]) <= 0.5 + 0.01
        x.disconnect()
