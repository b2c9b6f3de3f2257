"""``steer-sil uds``: the tester command against an ECU node during a lockstep run."""

from __future__ import annotations

import contextlib
import io
import json
import threading
import uuid
from pathlib import Path

import pytest
from test_uds_isotp import _scenario

import steer_sil
from steer_sil.harness.cli.main import main
from steer_sil.harness.systems import codec_for
from steer_sil.harness.systems import get as get_system

_lock = threading.Lock()


def _uds(channel: str, *argv: str) -> tuple[int, str]:
    out, err = io.StringIO(), io.StringIO()
    with _lock, contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(["uds", "--bus", f"virtual:{channel}", "--timeout", "0.5", *argv])
    return rc, out.getvalue() + err.getvalue()


def test_the_tester_command_during_a_run(tmp_path: Path) -> None:
    channel = f"uds-cli-{uuid.uuid4().hex[:8]}"
    seen: dict[str, tuple[int, str]] = {}
    errors: list[BaseException] = []
    stop = threading.Event()

    def tester() -> None:
        try:
            for _ in range(200):  # until the ECU node is up
                rc, text = _uds(channel, "raw", "3E00")
                if rc == 0 or stop.is_set():
                    break
            seen["raw"] = (rc, text)
            seen["read-did"] = _uds(channel, "read-did", "0xF187", "0xDD03")
            for _ in range(100_000):  # until the CRC fault at 0.5 s is confirmed
                seen["read-dtc"] = _uds(channel, "read-dtc", "--mask", "0x08")
                if "TAS_CRC" in seen["read-dtc"][1] or stop.is_set():
                    break
            seen["session"] = _uds(channel, "session", "2")
            seen["routine"] = _uds(channel, "routine", "0x0200")
            seen["write-did"] = _uds(channel, "write-did", "0xFD00", "01")
            seen["clear"] = _uds(channel, "clear")
        except BaseException as e:  # reported by the test
            errors.append(e)

    # imports, the parser and the codec made in this thread first: CPython 3.11 may fail
    # to compile in two threads at once ("AST constructor recursion depth mismatch")
    assert _uds(channel, "describe")[0] == 0
    codec_for(get_system("eps"))
    thread = threading.Thread(target=tester, name="tester")
    thread.start()
    try:
        steer_sil.run(_scenario(tmp_path), bus=f"virtual:{channel}", out_dir=tmp_path / "run",
                      duration_s=10.0)
    finally:
        stop.set()
        thread.join(60.0)
    assert not thread.is_alive()
    assert not errors, errors
    assert seen["raw"] == (0, "7E00\n")
    rc, text = seen["read-did"]
    assert rc == 0 and "0xF187 = 5353494C2D455053 'SSIL-EPS'" in text
    assert "0xDD03 = " in text and "(ecu_state)" in text
    rc, text = seen["read-dtc"]
    assert rc == 0 and "C0545-83 0x454583 status 0x" in text and "CDTC" in text
    assert seen["session"][0] == 1
    assert seen["session"][1] == ("negative response: DiagnosticSessionControl NRC 0x7E "
                                  "SubFunctionNotSupportedInActiveSession\n")
    assert seen["routine"] == (0, "routine 0x0200 start: 71010200\n")
    assert seen["write-did"] == (0, "0xFD00 written\n")
    assert seen["clear"] == (0, "cleared 0xFFFFFF\n")


def test_usage_errors_are_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["uds", "--bus", "virtual:none", "--timeout", "0", "raw", "3E00"]) == 2
    assert "error: --timeout must be > 0 s, got 0.0" in capsys.readouterr().err
    assert main(["uds", "--bus", "virtual:none", "--dbc", "nothere.dbc", "reset"]) == 2
    assert "error: --dbc nothere.dbc:" in capsys.readouterr().err


def test_describe_prints_the_description_as_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["uds", "describe"]) == 0
    desc = json.loads(capsys.readouterr().out)
    assert desc["ecus"]["eps"]["dtcs"][0] == {
        "code": "C0545-83", "number": 0x454583, "name": "TAS_CRC", "bit": 0, "warning": True,
        "description": "TAS_Torque (hand-torque sensor): CRC error"}
    assert desc["ecus"]["tractor"]["can_ids"]["physical"] == 0x7A1
    assert {r["rid"] for r in desc["routines"]} == {0x0200, 0x0201, 0x0202}
