"""The DTC tables and the ISO 14229-1 DTC status model (steer_sil.ecu.dtc).

The property test drives :class:`DtcStore` with random fault patterns (test results,
operation cycles, clears, DTC setting off/on) and checks every status byte and
counter against :class:`RefDtc` below: a separate, literal transcription of the
standard's status-bit transitions (ISO 14229-1:2020 Annex D.2, figures D.3-D.10),
one boolean per bit, written without the store's masks and fast path.
"""

from __future__ import annotations

from dataclasses import dataclass

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from steer_sil.ecu.autosteer_calibration import AsDtc, DtcBits
from steer_sil.ecu.diagnostics import Dtc
from steer_sil.ecu.dtc import (
    EPS_DTCS,
    DtcEntry,
    DtcStore,
    DtcTable,
    dtc_code,
    dtc_number,
    tractor_dtcs,
)


@dataclass
class RefDtc:
    """One DTC as the standard's state model describes it."""

    confirm_after: int
    age_after: int
    heal_after: int
    warning: bool = True
    tf: bool = False
    tftoc: bool = False
    pending: bool = False
    confirmed: bool = False
    tncslc: bool = True
    tfslc: bool = False
    tnctoc: bool = True
    wir: bool = False
    trips: int = 0
    aging: int = 0
    healing: int = 0
    occurrences: int = 0

    def byte(self) -> int:
        bits = (self.tf, self.tftoc, self.pending, self.confirmed, self.tncslc, self.tfslc,
                self.tnctoc, self.wir)
        return sum(1 << i for i, b in enumerate(bits) if b)

    def result(self, failed: bool) -> None:
        # D.3 testFailed: 1 on a failed result, 0 on a passed one
        # D.5/D.8 the "not completed" bits go to 0 with any completed test
        self.tncslc = False
        self.tnctoc = False
        if not failed:
            self.tf = False
            return
        if not self.tf:
            self.occurrences += 1
        self.tf = True
        if not self.tftoc:  # the first failure of this operation cycle counts a trip
            self.trips += 1
        self.tftoc = True  # D.4
        self.tfslc = True  # D.7
        self.pending = True  # D.5
        if self.trips >= self.confirm_after:  # D.6
            self.confirmed = True
            if self.warning:  # D.10
                self.wir = True
        self.aging = 0
        self.healing = 0

    def cycle(self) -> None:
        passed_cycle = not self.tftoc and not self.tnctoc
        if passed_cycle and self.pending:
            self.pending = False
            self.trips = 0
        if passed_cycle and self.confirmed:
            self.aging += 1
            if self.aging == self.age_after:
                self.confirmed = False
                self.aging = 0
        if passed_cycle and self.wir:
            self.healing += 1
            if self.healing == self.heal_after:
                self.wir = False
                self.healing = 0
        self.tftoc = False
        self.tnctoc = True

    def clear(self) -> None:
        fresh = RefDtc(self.confirm_after, self.age_after, self.heal_after, self.warning)
        self.__dict__.update(fresh.__dict__)


_TABLE = DtcTable("test", (
    DtcEntry("A", "C0001-01", 1 << 0, "a"),
    DtcEntry("B", "C0001-02", 1 << 1, "b", warning=False),
    DtcEntry("C", "C0001-03", 1 << 2, "c"),
), (), confirmation_threshold=2, aging_threshold=3, healing_threshold=2)

_event = st.one_of(
    st.tuples(st.just("word"), st.integers(0, 7)),
    st.tuples(st.just("cycle"), st.just(0)),
    st.tuples(st.just("clear"), st.just(0)),
    st.tuples(st.just("setting"), st.booleans()),
)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.lists(_event, max_size=60),
       st.sampled_from([(1, 1, 1), (2, 3, 2), (3, 40, 3)]))
def test_status_bytes_follow_the_standards_state_model(
        events: list[tuple[str, int]], thresholds: tuple[int, int, int]) -> None:
    c, a, h = thresholds
    table = DtcTable("test", _TABLE.entries, (), confirmation_threshold=c, aging_threshold=a,
                     healing_threshold=h)
    store = DtcStore(table)
    refs = [RefDtc(c, a, h, e.warning) for e in table.entries]
    enabled = True
    for kind, arg in events:
        if kind == "word":
            store.update(arg, {})
            if enabled:
                for i, r in enumerate(refs):
                    r.result(bool(arg >> i & 1))
        elif kind == "cycle":
            store.new_operation_cycle()
            for r in refs:
                r.cycle()
        elif kind == "clear":
            store.clear()
            for r in refs:
                r.clear()
        else:
            store.setting_enabled = enabled = bool(arg)
        for e, r in zip(table.entries, refs):
            rec = store.records[e.number]
            assert rec.status == r.byte(), (e.name, kind, arg)
            assert rec.occurrences == r.occurrences
            assert rec.extended(0x02) == min(255, r.aging)


def test_a_fault_in_one_cycle_then_healthy_cycles_ages_and_heals() -> None:
    store = DtcStore(_TABLE)
    a = dtc_number("C0001-01")
    store.update(1, {})
    assert store.records[a].status == 0x27  # TF TFTOC PDTC TFSLC: not yet confirmed (2 trips)
    store.new_operation_cycle()
    store.update(1, {})
    assert store.records[a].status == 0xAF  # second trip: confirmed, warning indicator
    # the cycle that failed ends (still pending); two failure-free ones: pending off,
    # the warning indicator healed
    for expected in (0xAC, 0xA8, 0x28):
        store.new_operation_cycle()
        store.update(0, {})
        assert store.records[a].status == expected
    store.new_operation_cycle()
    assert store.records[a].status == 0x60  # aged out after 3 failure-free cycles
    assert store.records[a].aged == 1


def test_the_snapshot_is_taken_at_the_first_and_the_latest_failure() -> None:
    store = DtcStore(EPS_DTCS)
    n = dtc_number("C0545-83")
    store.update(int(Dtc.TAS_CRC), {"time_s": 1.0, "hand_torque_Nm": 2.5})
    store.update(0, {"time_s": 1.001})
    store.update(int(Dtc.TAS_CRC), {"time_s": 2.0, "hand_torque_Nm": -1.0})
    rec = store.records[n]
    assert rec.first_snapshot is not None and rec.last_snapshot is not None
    assert rec.first_snapshot["time_s"] == 1.0 and rec.last_snapshot["time_s"] == 2.0
    assert rec.last_snapshot["hand_torque_Nm"] == -1.0
    assert rec.occurrences == 2


def test_every_condition_of_the_dtc_words_has_one_dtc() -> None:
    eps = {e.name: e.mask for e in EPS_DTCS.entries}
    assert eps == {str(m.name): int(m) for m in Dtc}
    tractor = {e.name: e.mask for e in tractor_dtcs().entries}
    assert tractor == {str(m.name): int(m) for m in AsDtc}
    moved = tractor_dtcs(DtcBits(was_crc=31))
    assert next(e for e in moved.entries if e.name == "WAS_CRC").mask == 1 << 31
    for table in (EPS_DTCS, tractor_dtcs()):
        assert all(e.code.startswith("C") for e in table.entries)


def test_dtc_numbers_round_trip_and_bad_codes_are_one_line() -> None:
    assert dtc_number("C0545-83") == 0x454583
    assert dtc_code(0x454583) == "C0545-83"
    assert dtc_code(dtc_number("U3FFF-FF")) == "U3FFF-FF"
    with pytest.raises(ValueError, match='expected a DTC like "C0545-83"'):
        dtc_number("C545-83")


def test_a_table_refuses_a_duplicate_dtc() -> None:
    with pytest.raises(ValueError, match="DTC C0001-01 of B is already A's"):
        DtcTable("x", (DtcEntry("A", "C0001-01", 1, "a"), DtcEntry("B", "C0001-01", 2, "b")),
                 ())
