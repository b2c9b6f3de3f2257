"""The XCP slave's protocol layer and the EPS ECU's XCP memory, bytes in and out (no bus)."""

from __future__ import annotations

import dataclasses
import doctest
import struct

import pytest

import steer_sil.ecu.xcp_eps
import steer_sil.ecu.xcp_memory
import steer_sil.ecu.xcp_slave
import steer_sil.ecu.xcp_tractor
from steer_sil.ecu import xcp_slave as x
from steer_sil.ecu.autosteer import AutosteerController
from steer_sil.ecu.autosteer_calibration import load_tractor_calibration
from steer_sil.ecu.calibration import load_calibration
from steer_sil.ecu.controller import EpsController
from steer_sil.ecu.xcp_eps import EpsXcpImage
from steer_sil.ecu.xcp_memory import CAL_BASE, MEAS_BASE
from steer_sil.ecu.xcp_tractor import TractorXcpImage


def _image() -> EpsXcpImage:
    return EpsXcpImage(EpsController(load_calibration("eps")))


def _connected() -> tuple[EpsXcpImage, x.XcpSlave]:
    img = _image()
    s = img.slave()
    assert s.command(bytes([0xFF, 0x00]), 0.0)[0][0] == 0xFF
    return img, s


def _cmd(s: x.XcpSlave, *b: int, t: float = 0.0) -> bytes:
    out = s.command(bytes(b), t)
    assert len(out) == 1
    return out[0]


def _ok(s: x.XcpSlave, *b: int, t: float = 0.0) -> bytes:
    r = _cmd(s, *b, t=t)
    assert r[0] == 0xFF, r.hex(" ")
    return r


def _err(s: x.XcpSlave, *b: int) -> int:
    r = _cmd(s, *b)
    assert r[0] == 0xFE and len(r) == 2, r.hex(" ")
    return r[1]


def _set_mta(s: x.XcpSlave, addr: int) -> None:
    _ok(s, 0xF6, 0, 0, 0, *struct.pack("<I", addr))


def _upload(s: x.XcpSlave, addr: int, n: int) -> bytes:
    _set_mta(s, addr)
    return _pull(s, n)


def _pull(s: x.XcpSlave, n: int) -> bytes:
    out = b""
    while n:
        k = min(n, 7)
        out += _ok(s, 0xF5, k)[1:]
        n -= k
    return out


def _download(s: x.XcpSlave, addr: int, data: bytes) -> None:
    _set_mta(s, addr)
    for i in range(0, len(data), 6):
        chunk = data[i:i + 6]
        _ok(s, 0xF0, len(chunk), *chunk)


def test_doctests() -> None:
    for m in (steer_sil.ecu.xcp_slave, steer_sil.ecu.xcp_memory, steer_sil.ecu.xcp_eps,
              steer_sil.ecu.xcp_tractor):
        assert doctest.testmod(m).failed == 0, m.__name__


def test_connect_status_comm_mode_and_disconnect() -> None:
    s = _image().slave()
    assert s.command(bytes([0xFD]), 0.0) == []  # not connected: ignored
    r = _ok(s, 0xFF, 0x00)
    assert r == bytes([0xFF, 0x05, 0x80, 8, 8, 0, 1, 1])  # CAL/PAG + DAQ, Intel, optional
    assert _ok(s, 0xFD) == bytes([0xFF, 0, 0, 0, 0, 0])
    assert _ok(s, 0xFB)[7] == x.DRIVER_VERSION
    assert _err(s, 0xFC) == x.ERR_CMD_SYNCH
    assert _ok(s, 0xFE) == bytes([0xFF])
    assert s.command(bytes([0xFD]), 0.0) == []


def test_get_id_leaves_the_text_at_the_mta() -> None:
    _, s = _connected()
    r = _ok(s, 0xFA, 1)
    n = struct.unpack_from("<I", r, 4)[0]
    assert r[1] == 0  # mode 0: read it by UPLOAD
    assert _pull(s, n) == b"steer_sil_eps"
    assert struct.unpack_from("<I", _ok(s, 0xFA, 3), 4)[0] == 0  # no such text


def test_errors_unknown_syntax_range_access() -> None:
    _, s = _connected()
    assert _err(s, 0xC0) == x.ERR_CMD_UNKNOWN  # level-1 commands are not served
    assert _err(s, 0xF6, 0) == x.ERR_CMD_SYNTAX  # SET_MTA needs 8 bytes
    assert _err(s, 0xF5, 8) == x.ERR_OUT_OF_RANGE  # no block mode
    _set_mta(s, 0x0000_0100)
    assert _err(s, 0xF5, 4) == x.ERR_ACCESS_DENIED  # nothing there
    _set_mta(s, MEAS_BASE)
    assert _err(s, 0xF0, 1, 0) == x.ERR_ACCESS_DENIED  # measurements are read-only
    assert _err(s, 0xF4, 4, 0, 1, *struct.pack("<I", CAL_BASE)) == x.ERR_OUT_OF_RANGE  # ext 1
    assert s.errors == 6


def test_upload_short_upload_and_download_of_a_calibration_value() -> None:
    img, s = _connected()
    v = img.memory["Safety_MaxMotorTorque"]
    assert struct.unpack("<d", _upload(s, v.address, 8))[0] == 4.2
    r = _ok(s, 0xF4, 4, 0, 0, *struct.pack("<I", v.address))
    assert r[1:] == struct.pack("<d", 4.2)[:4]
    _download(s, v.address, struct.pack("<d", 2.5))
    assert struct.unpack("<d", _upload(s, v.address, 8))[0] == 2.5
    assert img.memory.ecu_dirty
    assert img.controller.cal.safety.max_motor_torque_Nm == 4.2  # not before the cycle
    assert img.apply()
    assert img.controller.cal.safety.max_motor_torque_Nm == 2.5
    assert not img.apply()  # nothing new


def test_reference_page_is_write_protected_and_selectable() -> None:
    img, s = _connected()
    v = img.memory["Comp_LeadTime"]
    _download(s, v.address, struct.pack("<d", 0.0))
    assert _ok(s, 0xEA, 0x01, 0)[3] == 0  # ECU on the working page
    _ok(s, 0xEB, 0x02, 0, 1)  # master to the reference page
    assert struct.unpack("<d", _upload(s, v.address, 8))[0] == 0.01
    _set_mta(s, v.address)
    assert _err(s, 0xF0, 1, 0) == x.ERR_WRITE_PROTECTED
    assert _err(s, 0xEB, 0x02, 0, 2) == x.ERR_PAGE_NOT_VALID
    assert _err(s, 0xEB, 0x02, 1, 0) == x.ERR_SEGMENT_NOT_VALID
    assert _err(s, 0xEA, 0x03, 0) == x.ERR_MODE_NOT_VALID
    img.apply()
    assert img.controller.cal.compensation.lead_time_s == 0.0
    _ok(s, 0xEB, 0x81, 0, 1)  # the ECU on the reference page (all segments)
    assert img.apply()
    assert img.controller.cal == img.reference


def test_an_invalid_calibration_is_refused_and_flagged() -> None:
    img, s = _connected()
    m = img.memory["SupportMap"]
    _download(s, m.address, struct.pack("<d", 5.0))  # M*_E(0, 0) must be 0
    assert not img.apply()
    assert img.refused == 1 and "must be 0" in img.last_refusal
    assert img.controller.cal == img.reference
    img.publish(img.controller.step(0.0))
    assert img.memory.measurement("XcpCalStatus") == 1.0


def _setup_daq(s: x.XcpSlave, img: EpsXcpImage, names: list[str], event: int,
               timestamp: bool = True, prescaler: int = 1) -> int:
    _ok(s, 0xD6)
    _ok(s, 0xD5, 0, 1, 0)
    _ok(s, 0xD4, 0, 0, 0, len(names) + 1)  # ODT 0 carries the time stamp only
    _ok(s, 0xD3, 0, 0, 0, 0, 0)
    for k in range(len(names)):
        _ok(s, 0xD3, 0, 0, 0, k + 1, 1)
    for k, n in enumerate(names):
        v = img.memory[n]
        _ok(s, 0xE2, 0, 0, 0, k + 1, 0)
        _ok(s, 0xE1, 0xFF, v.size, 0, *struct.pack("<I", v.address))
    _ok(s, 0xE0, 0x10 if timestamp else 0, 0, 0, event, 0, prescaler, 0)
    first_pid = _ok(s, 0xDE, 2, 0, 0)[1]
    _ok(s, 0xDD, 1)
    return first_pid


def test_daq_list_on_the_10ms_event_with_time_stamps() -> None:
    img, s = _connected()
    info = _ok(s, 0xDA)
    assert info[1] & 0x13 == 0x13 and struct.unpack_from("<H", info, 4)[0] == 2
    ev = _ok(s, 0xD7, 0, 1, 0)
    assert ev[4:6] == bytes([10, 6])  # 10 × 1 ms
    assert _pull(s, ev[3]) == b"cycle_10ms"
    pid = _setup_daq(s, img, ["HandTorque", "MotorTorqueRef"], event=1)
    assert _ok(s, 0xFD)[1] & 0x40  # DAQ running
    c = img.controller
    c.on_hand_torque(0.0, 0, True, 2.0, 0)
    got = []
    for k in range(100):
        t = k * 1e-3
        img.apply()
        for ch in img.publish(c.step(t)):
            got += [(t, d) for d in s.event(ch, t)]
    assert len(got) == 10 * 3  # 10 events, 3 ODTs each
    stamps = [struct.unpack_from("<I", d, 1)[0] for _, d in got if d[0] == pid]
    assert stamps == [10_000 * i for i in range(10)]
    assert all(struct.unpack_from("<f", d, 1)[0] == 2.0 for _, d in got if d[0] == pid + 1)
    assert _ok(s, 0xDF, 0, 0, 0)[1] & 0x40  # running
    _ok(s, 0xDD, 0)
    assert s.event(1, 0.1) == []


def test_daq_prescaler_and_clock() -> None:
    img, s = _connected()
    _setup_daq(s, img, ["Dtc"], event=0, timestamp=False, prescaler=3)
    n = sum(len(s.event(0, k * 1e-3)) for k in range(9))
    assert n == 3 * 2
    assert struct.unpack_from("<I", _ok(s, 0xDC, t=2.5), 4)[0] == 2_500_000


def test_daq_sequence_and_config_errors() -> None:
    img, s = _connected()
    _ok(s, 0xD6)
    assert _err(s, 0xD4, 0, 0, 0, 1) == x.ERR_SEQUENCE  # ALLOC_ODT before ALLOC_DAQ
    _ok(s, 0xD5, 0, 1, 0)
    assert _err(s, 0xD3, 0, 0, 0, 0, 1) == x.ERR_SEQUENCE  # ALLOC_ODT_ENTRY before ALLOC_ODT
    assert _err(s, 0xD5, 0, 1, 0) == x.ERR_SEQUENCE  # a second ALLOC_DAQ
    _ok(s, 0xD4, 0, 0, 0, 1)
    _ok(s, 0xD3, 0, 0, 0, 0, 2)
    assert _err(s, 0xD4, 0, 0, 0, 1) == x.ERR_SEQUENCE  # ALLOC_ODT after the entries
    assert _err(s, 0xE2, 0, 1, 0, 0, 0) == x.ERR_OUT_OF_RANGE  # DAQ list 1
    _ok(s, 0xE2, 0, 0, 0, 0, 0)
    v = img.memory["HandTorque"]
    _ok(s, 0xE1, 0xFF, 4, 0, *struct.pack("<I", v.address))
    assert _err(s, 0xE1, 0xFF, 4, 0, *struct.pack("<I", 0x100)) == x.ERR_ACCESS_DENIED
    _ok(s, 0xE1, 0xFF, 3, 0, *struct.pack("<I", v.address))
    _ok(s, 0xE0, 0x10, 0, 0, 0, 0, 1, 0)
    assert _err(s, 0xDE, 1, 0, 0) == x.ERR_DAQ_CONFIG  # 7 bytes + time stamp > 7
    assert _err(s, 0xE0, 0x02, 0, 0, 0, 0, 1, 0) == x.ERR_MODE_NOT_VALID  # STIM
    assert _err(s, 0xE0, 0x00, 0, 0, 9, 0, 1, 0) == x.ERR_OUT_OF_RANGE  # event 9
    _ok(s, 0xE0, 0x00, 0, 0, 0, 0, 1, 0)
    _ok(s, 0xDE, 1, 0, 0)
    assert _err(s, 0xE2, 0, 0, 0, 0, 0) == x.ERR_DAQ_ACTIVE
    _ok(s, 0xD6)
    _ok(s, 0xD5, 0, x.MAX_DAQ_LISTS, 0)
    _ok(s, 0xD6)
    assert _err(s, 0xD5, 0, x.MAX_DAQ_LISTS + 1, 0) == x.ERR_MEMORY_OVERFLOW


def test_the_same_writes_and_cycles_give_the_same_outputs() -> None:
    def run() -> list[float]:
        img, s = _connected()
        c = img.controller
        out = []
        for k in range(400):
            t = k * 1e-3
            c.on_hand_torque(t, k % 16, True, 2.0, 0)
            c.on_rotor(t, k % 16, True, 0.0, 0.0, 1)
            if k % 10 == 0:
                c.on_vehicle(t, (k // 10) % 16, True, 0.0, 0.0)
                c.on_inverter_status(t, (k // 10) % 16, True, 0.0, 0.0, 12.0, 1, 0)
            if k == 300:
                m = img.memory["SupportMap"]
                row0 = img.memory.value("SupportMap")
                assert isinstance(row0, tuple)
                data = struct.pack(f"<{len(row0)}d", *(0.5 * a for a in row0))
                _download(s, m.address, data)
            img.apply()
            y = c.step(t)
            img.publish(y)
            out.append(y.support_torque_ref_Nm)
        return out

    a, b = run(), run()
    assert a == b
    assert a[299] > 0.0 and a[301] == pytest.approx(0.5 * a[299], rel=0.05)


def test_the_tractor_image_retunes_the_loop_and_refuses_an_invalid_limit() -> None:
    c = AutosteerController(load_tractor_calibration("tractor"))
    img = TractorXcpImage(c)
    s = img.slave()
    _ok(s, 0xFF, 0)
    n = struct.unpack_from("<I", _ok(s, 0xFA, 1), 4)[0]
    assert _pull(s, n) == b"steer_sil_tractor"
    kp = img.memory["Ctrl_Kp"]
    assert struct.unpack("<d", _upload(s, kp.address, 8))[0] == c.cal.control.kp_V_per_deg
    _download(s, kp.address, struct.pack("<d", 0.3))
    assert img.apply() and c.cal.control.kp_V_per_deg == 0.3
    _download(s, img.memory["Ctrl_UMax"].address, struct.pack("<d", 10.0))  # 100 % duty
    assert not img.apply() and "max_duty_pct" in img.last_refusal
    assert c.cal.control.u_max_V == img.reference.control.u_max_V
    assert [e.cycle_ms for e in img.events] == [10, 100]
    assert img.publish(c.step(0.0)) == [0, 1]
    assert all(img.publish(c.step(0.01 * k)) == [0] for k in range(1, 10))
    assert img.memory.measurement("XcpCalStatus") == 1.0


def test_the_valve_loop_refuses_a_model_change_while_running() -> None:
    c = AutosteerController(load_tractor_calibration("tractor"))
    cal = c.cal
    with pytest.raises(ValueError, match="model_delay_s cannot change"):
        c.recalibrate(dataclasses.replace(cal, control=dataclasses.replace(
            cal.control, model_delay_s=0.2)))
    with pytest.raises(ValueError, match="sensor cannot change"):
        c.recalibrate(dataclasses.replace(cal, sensor=dataclasses.replace(
            cal.sensor, pot_offset_mm=1.0)))
