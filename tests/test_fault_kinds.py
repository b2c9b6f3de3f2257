"""The fault kinds are one table (harness/faults/kinds.py); the documents and both fault
forms (a scenario's [[faults]], ``log mutate``'s) follow it."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

from steer_sil.harness.faults import edits
from steer_sil.harness.faults.kinds import EDIT_KINDS, FAULT_KINDS, KINDS, FaultSpec, log_fields
from steer_sil.harness.faults.mutate import LogFaultSpec

DOCS = Path(__file__).resolve().parents[1] / "docs" / "faults.md"


def test_every_kind_is_one_row_with_its_arguments_and_edit() -> None:
    assert FAULT_KINDS == tuple(KINDS)
    spec_fields = {f.name for f in dataclasses.fields(FaultSpec)}
    orders = [row.edit_order for row in KINDS.values() if row.edit is not None]
    assert sorted(orders) == list(range(len(orders)))  # one place each in the edit order
    for name, row in KINDS.items():
        assert set(row.args) <= spec_fields, name
        assert (row.edit is None) == (row.edit_order is None), name
        if row.edit is not None:
            assert row.edit.__module__ == edits.__name__, name
        if row.log_arg is not None:
            assert row.log_arg in {f.name for f in dataclasses.fields(LogFaultSpec)}, name
    assert EDIT_KINDS == ("drop", "repeat", "stuck", "offset", "scale", "out-of-range",
                          "freeze-counter", "counter-jump", "crc", "length", "delay")


def test_a_scenario_fault_becomes_its_log_fault_through_the_table() -> None:
    f = FaultSpec(kind="delay", target="TAS_Torque", start_s=1.0, delay_ms=5.0)
    assert log_fields(f) == {"delay_s": 0.005}
    assert log_fields(FaultSpec(kind="counter-jump", target="TAS_Torque")) == {"jump": 2}
    assert log_fields(FaultSpec(kind="out-of-range", target="TAS_Torque.HandTorque")) == {
        "side": "high"}
    assert log_fields(FaultSpec(kind="crc", target="TAS_Torque")) == {}
    # every frame-editing kind's scenario form converts to a valid log fault
    for name in EDIT_KINDS:
        row = KINDS[name]
        target = "TAS_Torque.HandTorque" if row.signal else "TAS_Torque"
        args = {"delay_ms": 5.0, "value": 1.0, "factor": 2.0, "length": 3}
        f = FaultSpec(kind=name, target=target, start_s=0.5,
                      **{a: args[a] for a in row.args if a in args})
        LogFaultSpec(kind=name, message=f.message, signal=f.signal, start_s=f.start_s,
                     **log_fields(f))


def test_the_documents_list_every_kind() -> None:
    text = DOCS.read_text(encoding="utf-8")
    listed = re.findall(r"^\| `([a-z-]+)` \| (?:message|signal|node|bus)", text, re.M)
    assert set(listed) >= set(KINDS) - {"babble", "kill"}
    for name in KINDS:
        assert f"`{name}`" in text, name
