"""The EPS CAN matrix: strict loading, completeness, E2E layout, packaging."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import cantools
import pytest

from steer_sil import dbc

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[import-not-found,unused-ignore]

REPO = Path(__file__).resolve().parents[1]

# name: (id, sender, length, cycle ms, protected)
EXPECTED = {
    "TAS_Torque": (0x0A0, "TAS", 4, 1, True),
    "INV_Rotor": (0x0A8, "INV", 6, 1, True),
    "VGW_Vehicle": (0x0B0, "VGW", 6, 10, True),
    "ECU_MotorCmd": (0x090, "EPS_ECU", 8, 1, True),
    "INV_Status": (0x0C0, "INV", 8, 10, True),
    "ECU_Status": (0x098, "EPS_ECU", 8, 10, True),
    "ECU_Diag": (0x099, "EPS_ECU", 8, 10, True),
    "SIL_Tick": (0x7F0, "SIL", 16, 1, False),
    "SIL_Ack": (0x7F1, "EPS_ECU", 12, 1, False),
    "SIL_Control": (0x7F2, "SIL", 4, None, False),  # spontaneous
    "SIL_Request": (0x7F3, "EPS_ECU", 7, None, False),  # spontaneous
    "UDS_PhysReq": (0x7A0, "TESTER", 8, None, False),  # diagnostics: spontaneous
    "UDS_FuncReq": (0x7DF, "TESTER", 8, None, False),
    "UDS_Resp": (0x7A8, "EPS_ECU", 8, None, False),
    "XCP_Req": (0x7B0, "CALTOOL", 8, None, False),  # calibration: spontaneous
    "XCP_Resp": (0x7B1, "EPS_ECU", 8, None, False),
}


@pytest.fixture(scope="module")
def db() -> Any:
    return cantools.database.load_file(str(dbc.dbc_path("eps")), strict=True)


def test_found_via_dbc_path() -> None:
    path = dbc.dbc_path("eps")
    assert path.name == "eps.dbc"
    assert path.is_file()
    assert "eps" in dbc.available()


def test_listed_in_package_data() -> None:
    config = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    assert "*.dbc" in config["tool"]["setuptools"]["package-data"]["steer_sil.dbc"]
    assert config["tool"]["setuptools"]["packages"]["find"]["where"] == ["src"]
    assert (REPO / "src" / "steer_sil" / "dbc").resolve() == (REPO / "dbc").resolve()


def test_bus_attributes(db: Any) -> None:
    attrs = db.dbc.attributes
    assert attrs["Baudrate"].value == 1_000_000
    assert attrs["BusType"].value == "CAN"
    assert db.buses[0].baudrate == 1_000_000
    assert "1 Mbit/s" in db.buses[0].comment
    assert {n.name for n in db.nodes} == {"TAS", "INV", "VGW", "EPS_ECU", "SIL", "TESTER",
                                                 "CALTOOL"}
    assert all(n.comment for n in db.nodes)


def test_messages_as_specified(db: Any) -> None:
    assert {m.name for m in db.messages} == set(EXPECTED)
    for m in db.messages:
        frame_id, sender, length, cycle, _ = EXPECTED[m.name]
        assert (m.frame_id, m.senders, m.length, m.cycle_time) == (
            frame_id,
            [sender],
            length,
            cycle,
        ), m.name
        assert not m.is_extended_frame
        # the lockstep markers are CAN FD frames (12 bytes); every other frame is classic
        assert m.is_fd == (m.name in ("SIL_Tick", "SIL_Ack")), m.name
        assert m.send_type == ("Spontaneous" if cycle is None else "Cyclic"), m.name
        assert m.comment


def test_every_signal_documented(db: Any) -> None:
    for m in db.messages:
        for s in m.signals:
            where = f"{m.name}.{s.name}"
            assert s.unit, where
            assert s.minimum is not None and s.maximum is not None, where
            assert s.minimum < s.maximum, where
            assert s.comment, where
            assert s.byte_order == "little_endian", where
            assert s.receivers, where


def test_ranges_fit_the_raw_range(db: Any) -> None:
    # A written bound may exceed the last representable value by less than one step
    # (RotorAngle: 6.2831 rad vs 65535 counts = 6.28309 rad).
    for m in db.messages:
        for s in m.signals:
            lo, hi = (
                (-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1)
                if s.is_signed
                else (
                    0,
                    (1 << s.length) - 1,
                )
            )
            step = abs(s.scale)
            assert s.minimum > lo * s.scale + s.offset - step, f"{m.name}.{s.name}"
            assert s.maximum < hi * s.scale + s.offset + step, f"{m.name}.{s.name}"


def test_e2e_layout_on_every_product_frame(db: Any) -> None:
    data_ids = []
    for m in db.messages:
        protected = EXPECTED[m.name][4]
        assert protected == (not m.name.startswith(("SIL_", "UDS_", "XCP_"))), m.name
        assert ("E2EDataID" in m.dbc.attributes) == protected, m.name
        if not protected:
            assert "CRC" not in [s.name for s in m.signals]
            continue
        crc = m.get_signal_by_name("CRC")
        counter = m.get_signal_by_name("Counter")
        assert (crc.start, crc.length, crc.is_signed) == (0, 8, False), m.name
        assert (counter.start, counter.length, counter.is_signed) == (8, 4, False), m.name
        assert (counter.minimum, counter.maximum) == (0, 15)
        attrs = m.dbc.attributes
        # set explicitly on every protected message (the defaults are the same)
        assert (attrs["E2EProfile"].value, attrs["E2ECRCSignal"].value) == ("P02", "CRC")
        assert attrs["E2ECounterSignal"].value == "Counter"
        data_id = attrs["E2EDataID"].value
        assert 0 <= data_id <= 255
        data_ids.append(data_id)
    assert len(data_ids) == len(set(data_ids)) == 7


def test_motor_cmd_layout(db: Any) -> None:
    m = db.get_message_by_name("ECU_MotorCmd")
    layout = {s.name: (s.start, s.length, s.is_signed) for s in m.signals}
    assert layout == {
        "CRC": (0, 8, False),
        "Counter": (8, 4, False),
        "InverterEnable": (12, 1, False),
        "IdsRef": (16, 12, True),
        "IqsRef": (28, 12, True),
        "FieldAngle": (40, 12, False),
        "FieldSpeed": (52, 12, True),
    }
    assert m.get_signal_by_name("FieldAngle").scale == pytest.approx(2 * 3.141592653589793 / 4096)


def test_value_tables(db: Any) -> None:
    state = db.get_message_by_name("ECU_Status").get_signal_by_name("EcuState")
    assert {int(k): str(v) for k, v in state.choices.items()} == {
        0: "INIT",
        1: "FLUX_BUILD",
        2: "ASSIST",
        3: "RAMP_DOWN",
        4: "FAULT",
        5: "ASSIST_OFF",
    }
    control = db.get_message_by_name("SIL_Control")
    assert {str(v) for v in control.get_signal_by_name("SilCommand").choices.values()} == {
        "NONE",
        "START",
        "STOP",
        "ABORT",
    }
    assert len(control.get_signal_by_name("SilReason").choices) == 5
