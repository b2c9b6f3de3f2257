"""The generated A2L, read by an independent parser (pya2ldb), against what the slave serves."""

from __future__ import annotations

import doctest
import re
import struct
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("pya2l")

import pya2l
import pya2l.model as model

from steer_sil.ecu import xcp_slave as x
from steer_sil.ecu.autosteer import AutosteerController, AutosteerState
from steer_sil.ecu.autosteer_calibration import load_tractor_calibration
from steer_sil.ecu.calibration import load_calibration
from steer_sil.ecu.controller import EpsController
from steer_sil.ecu.xcp_eps import EpsXcpImage
from steer_sil.ecu.xcp_memory import DATATYPES, MemoryImage, Variable
from steer_sil.ecu.xcp_tractor import TractorXcpImage
from steer_sil.harness.xcp import a2l as a2l_module
from steer_sil.harness.xcp.a2l import a2l_text, eps_a2l, tractor_a2l, write_a2l
from steer_sil.harness.xcp.can import XcpCanSettings

_SIZES = {k: n for k, (_, n) in DATATYPES.items()}
_CODES = {k: c for k, (c, _) in DATATYPES.items()}


def _parse(tmp_path: Path, text: str) -> Any:
    p = tmp_path / "eps.a2l"
    write_a2l(p, text)
    assert not (tmp_path / "eps.a2l.tmp").exists()
    return pya2l.import_a2l(str(p), in_memory=True, progress_bar=False, loglevel="ERROR")


def _upload(s: x.XcpSlave, address: int, n: int) -> bytes:
    out = b""
    while len(out) < n:
        k = min(7, n - len(out))
        r = s.command(bytes([0xF4, k, 0, 0, *struct.pack("<I", address + len(out))]), 0.0)[0]
        assert r[0] == 0xFF, r.hex(" ")
        out += r[1:1 + k]
    return out


@pytest.fixture(scope="module")
def parsed(tmp_path_factory: pytest.TempPathFactory) -> tuple[EpsXcpImage, Any, str]:
    cal = load_calibration("eps")
    text = eps_a2l(cal)
    session = _parse(tmp_path_factory.mktemp("a2l"), text)
    return EpsXcpImage(EpsController(cal)), session, text


def test_the_a2l_is_ascii_and_names_every_variable_once(parsed: Any) -> None:
    img, s, text = parsed
    text.encode("ascii")
    names = ({m.name for m in s.query(model.Measurement).all()}
             | {c.name for c in s.query(model.Characteristic).all()}
             | {a.name for a in s.query(model.AxisPts).all()})
    assert names == {v.name for v in img.memory.variables}
    assert s.query(model.ModCommon).one().byte_order.byteOrder == "MSB_LAST"  # Intel


def test_measurements_match_the_slave(parsed: Any) -> None:
    img, s, _ = parsed
    c = img.controller
    c.on_hand_torque(0.0, 0, True, 1.25, 0)
    img.publish(c.step(0.0))
    slave = img.slave()
    slave.command(bytes([0xFF, 0]), 0.0)
    for m in s.query(model.Measurement).all():
        v = img.memory[m.name]
        assert (m.ecu_address.address, m.datatype) == (v.address, v.datatype)
        assert (m.lowerLimit, m.upperLimit) == (v.lower, v.upper)
        raw = _upload(slave, m.ecu_address.address, _SIZES[m.datatype])
        assert struct.unpack("<" + _CODES[m.datatype], raw)[0] == img.memory.measurement(m.name)
    assert img.memory.measurement("HandTorque") == 1.25
    ecu_state = s.query(model.Measurement).filter_by(name="EcuState").one()
    vtab = s.query(model.CompuVtab).filter_by(name="VT_EcuState").one()
    assert ecu_state.conversion == "CM_EcuState"
    assert [p.outVal for p in vtab.pairs][:3] == ["INIT", "FLUX_BUILD", "ASSIST"]


def test_calibration_objects_match_the_slave_and_the_calibration(parsed: Any) -> None:
    img, s, _ = parsed
    cal = img.reference
    slave = img.slave()
    slave.command(bytes([0xFF, 0]), 0.0)
    layouts = {r.name: r for r in s.query(model.RecordLayout).all()}
    axes = {a.name: a for a in s.query(model.AxisPts).all()}
    for a in axes.values():
        rl = layouts[a.depositAttr]
        dt = rl.axis_pts_x.datatype
        raw = _upload(slave, a.address, a.maxAxisPoints * _SIZES[dt])
        vals = struct.unpack(f"<{a.maxAxisPoints}{_CODES[dt]}", raw)
        want = {"SupportMap_HandTorque": cal.support_map.hand_torque_Nm,
                "SupportMap_VehicleSpeed": cal.support_map.vehicle_speed_kph}[a.name]
        assert vals == want
    chars = {c.name: c for c in s.query(model.Characteristic).all()}
    m = chars["SupportMap"]
    assert m.type == "MAP"
    rl = layouts[m.deposit]
    assert (rl.fnc_values.datatype, rl.fnc_values.indexMode) == ("FLOAT64_IEEE", "ROW_DIR")
    descr = m.axis_descr
    assert [(d.attribute, d.axis_pts_ref.axisPoints) for d in descr] == [
        ("COM_AXIS", "SupportMap_HandTorque"), ("COM_AXIS", "SupportMap_VehicleSpeed")]
    nx, ny = (d.maxAxisPoints for d in descr)
    raw = _upload(slave, m.address, nx * ny * 8)
    flat = struct.unpack(f"<{nx * ny}d", raw)
    rows = tuple(flat[j * nx:(j + 1) * nx] for j in range(ny))  # ROW_DIR: x fastest
    assert rows == cal.support_map.support_Nm
    for name, want in (("Comp_LeadTime", cal.compensation.lead_time_s),
                       ("Safety_MaxMotorTorque", cal.safety.max_motor_torque_Nm),
                       ("Safety_DriverOverride", cal.safety.driver_override_Nm)):
        c = chars[name]
        assert c.type == "VALUE" and layouts[c.deposit].fnc_values.datatype == "FLOAT64_IEEE"
        assert struct.unpack("<d", _upload(slave, c.address, 8))[0] == want
        assert c.lowerLimit <= want <= c.upperLimit
    segs = {g.name: g for g in s.query(model.MemorySegment).all()}
    assert (segs["Calibration"].address, segs["Calibration"].size) == (
        0x10000, img.memory.cal_size)
    assert (segs["Measurements"].address, segs["Measurements"].size) == (
        0x20000, img.memory.meas_size)


def _if_data(s: Any) -> str:
    raws = [i.raw for i in s.query(model.IfData).all()]
    module = [r for r in raws if "XCP_ON_CAN" in r]
    assert len(module) == 1
    return " ".join(module[0].split())


def test_the_xcp_on_can_if_data_states_the_slave(parsed: Any) -> None:
    img, s, _ = parsed
    text = _if_data(s)
    assert "CAN_ID_MASTER 0x7B0 CAN_ID_SLAVE 0x7B1 BAUDRATE 500000" in text
    assert f"PROTOCOL_LAYER 0x0100 1000 1000 1000 1000 1000 1000 1000 {x.MAX_CTO} {x.MAX_DTO}" \
        in text
    assert "/begin DAQ DYNAMIC 16 2 0 " in text and "SIZE_DWORD UNIT_1US" in text
    events = re.findall(r'/begin EVENT "([^"]+)" "[^"]*" (\d+) DAQ 0xFF (\d+) 6 (\d+)', text)
    slave = img.slave()
    slave.command(bytes([0xFF, 0]), 0.0)
    for name, number, cycle, _prio in events:
        r = slave.command(bytes([0xD7, 0, int(number), 0]), 0.0)[0]
        assert (r[0], r[3], r[4], r[5]) == (0xFF, len(name), int(cycle), 6)
    assert [e[0] for e in events] == ["cycle_1ms", "cycle_10ms"]


def test_settings_reach_the_if_data(tmp_path: Path) -> None:
    st = XcpCanSettings(request_id=0x18DA10F1, response_id=0x18DAF110, extended=True,
                        bitrate=250_000, pad=True)
    s = _parse(tmp_path, eps_a2l(load_calibration("ebus"), st))
    text = _if_data(s)
    assert "CAN_ID_MASTER 0x98DA10F1 CAN_ID_SLAVE 0x98DAF110 BAUDRATE 250000" in text
    assert "MAX_DLC_REQUIRED" in text


def test_the_cli_writes_the_file(tmp_path: Path) -> None:
    out = tmp_path / "x.a2l"
    p = subprocess.run([sys.executable, "-m", "steer_sil.harness.cli", "a2l", "-o", str(out),
                        "--system", "tractor",
                        "--request-id", "0x7A0", "--response-id", "0x7A1"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "CAN_ID_MASTER 0x7A0 CAN_ID_SLAVE 0x7A1" in out.read_text()
    assert "/begin PROJECT steer_sil_tractor" in out.read_text()
    bad = subprocess.run([sys.executable, "-m", "steer_sil.harness.cli", "a2l",
                          "--request-id", "0x7A0", "--response-id", "0x7A0"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and bad.stderr.startswith("error: XcpCanSettings")


def test_the_tractor_a2l_matches_its_slave(tmp_path: Path) -> None:
    cal = load_tractor_calibration("tractor")
    s = _parse(tmp_path, tractor_a2l(cal))
    img = TractorXcpImage(AutosteerController(cal))
    slave = img.slave()
    slave.command(bytes([0xFF, 0]), 0.0)
    chars = s.query(model.Characteristic).all()
    meas = s.query(model.Measurement).all()
    assert {c.name for c in chars} | {m.name for m in meas} == {
        v.name for v in img.memory.variables}
    for c in chars:
        v = img.memory[c.name]
        assert (c.type, c.address) == ("VALUE", v.address)
        assert struct.unpack("<d", _upload(slave, c.address, 8))[0] == img.memory.value(c.name)
    for m in meas:
        assert m.ecu_address.address == img.memory[m.name].address
    vtab = s.query(model.CompuVtab).filter_by(name="VT_AsState").one()
    assert [p.outVal for p in vtab.pairs] == [st.name for st in AutosteerState]
    assert "CAN_ID_MASTER 0x7B0" in _if_data(s) and '"cycle_100ms"' in _if_data(s)
    assert img.memory.value("Ctrl_Kp") == cal.control.kp_V_per_deg


def test_doctests_and_unit_names() -> None:
    assert doctest.testmod(a2l_module).failed == 0
    img = EpsXcpImage(EpsController(load_calibration("eps")))
    rows = [Variable("a", "MEASUREMENT", "UBYTE", "km/h", "a", 0, 1),
            Variable("b", "MEASUREMENT", "UBYTE", "km_h", "b", 0, 1)]
    with pytest.raises(ValueError, match="same COMPU_METHOD name"):
        a2l_text(MemoryImage(rows, {}), img.events, XcpCanSettings(), project="p",
                 module="m", description="d", version="0")
