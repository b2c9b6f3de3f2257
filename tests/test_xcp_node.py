"""The ECU node with XCP on (EcuNode(xcp=...)): pyxcp measures and calibrates a lockstep run.

The plant and the ECU node run as threads on python-can's ``virtual`` bus, as
``steer-sil run`` runs them there; pyxcp's master is a third party on the bus.
"""

from __future__ import annotations

import struct
import threading
from pathlib import Path
from typing import Any

import can
import pytest

pytest.importorskip("pyxcp")

from pyxcp.daq_stim import DaqList
from pyxcp.master import Master
from xcp_master import WAIT_S, Collect, app, download

from steer_sil.ecu.calibration import load_calibration
from steer_sil.harness.nodes.ecu import EcuConfigError, EcuNode
from steer_sil.harness.nodes.node import Mode, StopFlag
from steer_sil.harness.nodes.plant import PlantNode
from steer_sil.harness.run.summary import DT_S
from steer_sil.harness.scenario.model import load_scenario
from steer_sil.harness.systems.eps.ecu import EpsEcu
from steer_sil.harness.xcp.can import XcpCanSettings

EPS = ("eps-standstill-sine", {}, "steer_sil_eps", 1,
       ("HandTorque", "MotorTorqueRef", "SupportTorqueRef"), "Safety_MaxMotorTorque")
"""Scenario, its changes (for 1 s), GET_ID 1, the 10 ms event, measurements, the value
downloaded."""
TRACTOR = ("tractor-track", {"guidance.set_points": [[0.2, 5.0]], "guidance.sine_start_s": 0.9},
           "steer_sil_tractor", 0, ("WheelAngle", "InputVoltage", "DutyB"), "Ctrl_Kp")


def _lockstep(tmp_path: Path, channel: str, value: float | None,
              what: tuple[str, dict[str, Any], str, int, tuple[str, ...], str] = EPS,
              ) -> tuple[Any, Any]:
    """A 1 s lockstep run with a DAQ list on the 10 ms event; before it, optionally, a
    download of ``value`` into a calibration value."""
    scenario, changes, ident, event, names, target = what
    n = 100
    scen = load_scenario(scenario).with_values({"duration_s": 1.0, **changes})
    tmp_path.mkdir()
    buses = [can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
             for _ in range(3)]
    plant_bus, ecu_bus, master_bus = buses
    stops = (StopFlag(), StopFlag())
    try:
        ecu = EcuNode(ecu_bus, scen, Mode.LOCKSTEP, stops[1], dt_s=DT_S, run_id=7,
                      xcp=XcpCanSettings())
        plant = PlantNode(plant_bus, scen, Mode.LOCKSTEP, tmp_path, stops[0], dt_s=DT_S,
                          run_id=7)
        assert ecu.xcp is not None
        mem = ecu.xcp.image.memory
        lst = DaqList(name="daq_10ms", event_num=event, stim=False, enable_timestamps=True,
                      measurements=[(n, mem[n].address, 0, "F32") for n in names],
                      priority=0, prescaler=1)
        policy = Collect([lst], expect=n)
        results: dict[str, Any] = {}
        threads = [threading.Thread(target=lambda n=n, node=node: results.__setitem__(
            n, node.run()), name=f"test-{n}") for n, node in (("ecu", ecu), ("plant", plant))]
        threads[0].start()  # the ECU first: it serves XCP while it waits for the plant
        with Master("can", config=app(), policy=policy, transport_layer_interface=master_bus) \
                as x:
            x.connect()
            x.getCommModeInfo()
            assert x.identifier(1) == ident
            if value is not None:
                download(x, mem[target].address, struct.pack("<d", value))
            policy.setup()
            policy.start()
            threads[1].start()
            threads[1].join()
            threads[0].join()
            assert policy.done.wait(WAIT_S), f"{len(policy.rows)} of {n} samples"
            # the run is over and the ECU with it: no one to stop the DAQ or disconnect
    finally:
        for s in stops:
            s.set("test over")
        for b in buses:
            b.shutdown()
    assert results["plant"].end_reason == "end of scenario"
    names = [h[0] for h in lst.headers]
    return results["ecu"], [(ts, dict(zip(names, p))) for _, ts, p in policy.rows]


def test_pyxcp_measures_a_lockstep_run_and_a_download_limits_its_torque(tmp_path: Path) -> None:
    ecu, rows = _lockstep(tmp_path / "a", "xcp-node-a", None)
    assert [ts for ts, _ in rows] == [10_000_000 * i for i in range(100)]  # ECU time, ns
    assert max(abs(r["MotorTorqueRef"]) for _, r in rows) > 0.5
    assert ecu.controller["xcp"]["applied"] == 0 and ecu.controller["xcp"]["commands"] > 10

    limited, rows_b = _lockstep(tmp_path / "b", "xcp-node-b", 0.5)
    assert limited.controller["xcp"]["applied"] == 1
    assert [ts for ts, _ in rows_b] == [ts for ts, _ in rows]
    assert max(abs(r["MotorTorqueRef"]) for _, r in rows_b) <= 0.5 + 1e-6
    assert rows_b != rows
    _, rows_c = _lockstep(tmp_path / "c", "xcp-node-c", 0.5)
    assert rows_c == rows_b  # the same write before the same run: the same samples


def test_pyxcp_retunes_the_tractor_loop_gain_before_a_lockstep_run(tmp_path: Path) -> None:
    ecu, rows = _lockstep(tmp_path / "a", "xcp-node-ta", None, TRACTOR)
    tuned, rows_b = _lockstep(tmp_path / "b", "xcp-node-tb", 0.2, TRACTOR)
    assert [ts for ts, _ in rows] == [10_000_000 * i for i in range(100)]
    assert [ts for ts, _ in rows_b] == [ts for ts, _ in rows]
    assert (ecu.controller["xcp"]["applied"], tuned.controller["xcp"]["applied"]) == (0, 1)
    assert rows_b != rows  # a third of the gain: another command


class _Wrapped:
    """A user's ECU class (here around the bundled one): it has no XCP memory table."""

    def __init__(self, scenario: Any, codec: Any) -> None:
        self._inner = EpsEcu(load_calibration("eps"), codec)
        self.inputs, self.outputs = self._inner.inputs, self._inner.outputs
        self.period_s = self._inner.period_s
        self.feed, self.invalid = self._inner.feed, self._inner.invalid
        self.cycle, self.stats = self._inner.cycle, self._inner.stats


def test_the_node_refuses_xcp_where_it_cannot_serve_it() -> None:
    bus = can.Bus(interface="virtual", channel="xcp-node-refuse", receive_own_messages=False)
    try:
        with pytest.raises(EcuConfigError, match="bundled EPS, e-bus and tractor ECUs only"):
            EcuNode(bus, load_scenario("eps-standstill-sine"), Mode.LOCKSTEP, StopFlag(),
                    ecu_class=_Wrapped, xcp=XcpCanSettings())
        with pytest.raises(EcuConfigError, match="0x90 is a frame of the system's DBC"):
            EcuNode(bus, load_scenario("eps-standstill-sine"), Mode.LOCKSTEP, StopFlag(),
                    xcp=XcpCanSettings(request_id=0x90))
    finally:
        bus.shutdown()
