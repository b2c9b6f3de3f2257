"""Property tests of the compiled codec over every message of every bundled matrix.

* encode -> decode round trips within one step (LSB) for values drawn from the DBC
  range, and the payload is the one cantools packs (CRC patched in by P02);
* random payloads of random lengths never raise anything but ``CodecError``, and
  payloads of the right length decode exactly as cantools decodes them;
* a flipped byte in a protected frame is always reported;
* the P02 CRC equals ``cantools.autosar.compute_profile2_crc``.

Hypothesis runs without its example database (``database=None``). Its other
storage, the cache of constants its pytest plugin mines from the source while
collecting (before any fixture runs), goes to a temporary directory set when
this module is imported and removed at exit: nothing is written into the
repository or the working directory.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import fields
from typing import Any

import can
import pytest
from cantools.autosar import compute_profile2_crc
from helpers import FRAMES, bundled_codec
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.configuration import set_hypothesis_home_dir

from steer_sil.harness.can.codec import Codec
from steer_sil.harness.can.database import CodecError
from steer_sil.harness.can.e2e import profile2_crc
from steer_sil.harness.can.matrix import Matrix
from steer_sil.harness.can.message import MessageCodec

_HYPOTHESIS_HOME = tempfile.TemporaryDirectory(prefix="steer-sil-hypothesis-")
set_hypothesis_home_dir(_HYPOTHESIS_HOME.name)

SETTINGS = settings(max_examples=25, deadline=None, database=None)

MATRICES = {name: Matrix(name) for name in ("eps", "ebus", "tractor")}
CODECS = {name: bundled_codec(name) for name in MATRICES}
MESSAGES = [(dbc, name) for dbc, m in MATRICES.items() for name in m.messages]
PROTECTED = [(dbc, name) for dbc, name in MESSAGES if MATRICES[dbc].protected(name)]
SPECS = [(dbc, spec) for dbc in MATRICES for spec in FRAMES[dbc]]


def ids(case: Any) -> str:
    return str(getattr(case, "message", case))


def data_signals(dbc: str, name: str) -> list[Any]:
    """The cantools signals of a message except the E2E CRC and counter."""
    m = MATRICES[dbc].message(name)
    skip = () if m.e2e is None else (m.e2e.crc_signal, m.e2e.counter_signal)
    message = MATRICES[dbc].db.get_message_by_name(name)
    return [s for s in message.signals if s.name not in skip]


def value_strategy(signal: Any) -> st.SearchStrategy[Any]:
    """Values within the DBC range: integers for integer-valued signals, else floats."""
    lo, hi = signal.minimum, signal.maximum
    if float(signal.scale).is_integer() and float(signal.offset).is_integer():
        return st.integers(math.ceil(lo), math.floor(hi))
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def values_strategy(dbc: str, name: str) -> st.SearchStrategy[dict[str, Any]]:
    return st.fixed_dictionaries({s.name: value_strategy(s) for s in data_signals(dbc, name)})


@pytest.mark.parametrize(("dbc", "name"), MESSAGES, ids=lambda c: str(c))
@SETTINGS
@given(data=st.data())
def test_round_trip_within_one_step_and_cantools_bytes(
    dbc: str, name: str, data: st.DataObject
) -> None:
    m: MessageCodec = MATRICES[dbc].message(name)
    values = data.draw(values_strategy(dbc, name))
    counter = None if m.e2e is None else data.draw(st.integers(0, m.e2e.counter_modulus - 1))
    payload = m.encode(values, counter=counter)
    decoded = m.decode(payload)
    for signal in data_signals(dbc, name):
        sent, got = values[signal.name], decoded[signal.name]
        assert abs(got - sent) <= abs(signal.scale) * (1 + 1e-9), signal.name
    assert m.check(payload) == (counter, None if counter is None else True)
    # the bytes cantools packs for the same values (its own rounding), CRC patched in
    cmsg = MATRICES[dbc].db.get_message_by_name(name)
    full = dict(values)
    if m.e2e is not None:
        full |= {m.e2e.crc_signal: 0, m.e2e.counter_signal: counter}
    reference = bytearray(cmsg.encode(full, scaling=True, strict=True))
    if m.e2e is not None:
        reference[0] = compute_profile2_crc(bytes(reference), m.e2e.data_id)
    assert payload == bytes(reference)


@pytest.mark.parametrize(("dbc", "name"), MESSAGES, ids=lambda c: str(c))
@SETTINGS
@given(payload=st.binary(min_size=0, max_size=64), extended=st.booleans())
def test_random_payloads_raise_only_codec_errors(
    dbc: str, name: str, payload: bytes, extended: bool
) -> None:
    matrix, codec = MATRICES[dbc], CODECS[dbc]
    m = matrix.message(name)
    msg = can.Message(arbitration_id=m.frame_id, is_extended_id=extended, data=payload)
    for decode in (matrix.decode, codec.decode, codec.decode_signals):
        try:
            decode(msg)
        except CodecError:
            assert extended or len(payload) != m.length
        else:
            assert not extended and len(payload) == m.length
    if len(payload) == m.length:
        theirs = matrix.db.get_message_by_name(name).decode(payload, decode_choices=False)
        ours = m.decode(payload)
        assert ours == theirs
        assert [type(v) for v in ours.values()] == [type(v) for v in theirs.values()]


@pytest.mark.parametrize(("dbc", "name"), PROTECTED, ids=lambda c: str(c))
@SETTINGS
@given(data=st.data())
def test_a_flipped_byte_is_always_reported(dbc: str, name: str, data: st.DataObject) -> None:
    m = MATRICES[dbc].message(name)
    assert m.e2e is not None
    counter = data.draw(st.integers(0, m.e2e.counter_modulus - 1))
    payload = bytearray(m.encode(data.draw(values_strategy(dbc, name)), counter=counter))
    index = data.draw(st.integers(0, m.length - 1))
    payload[index] ^= data.draw(st.integers(1, 255))
    msg = can.Message(arbitration_id=m.frame_id, is_extended_id=False, data=payload)
    for decoded in (MATRICES[dbc].decode(msg), CODECS[dbc].decode(msg)):
        assert decoded.crc_ok is False or decoded.counter != counter


@SETTINGS
@given(payload=st.binary(min_size=2, max_size=64), data_id=st.integers(0, 255))
def test_crc_equals_cantools_profile2(payload: bytes, data_id: int) -> None:
    # (cantools returns None for payloads shorter than 2 bytes)
    assert profile2_crc(payload, data_id) == compute_profile2_crc(payload, data_id)


@pytest.mark.parametrize(("dbc", "name"), PROTECTED, ids=lambda c: str(c))
@SETTINGS
@given(data=st.data())
def test_compiled_crc_equals_cantools_profile2(dbc: str, name: str, data: st.DataObject) -> None:
    m = MATRICES[dbc].message(name)
    assert m.e2e is not None
    payload = data.draw(st.binary(min_size=m.length, max_size=m.length))
    signed = m.sign(payload)
    assert signed[0] == compute_profile2_crc(signed, m.e2e.data_id)
    assert m.check(signed)[1] is True


def field_strategy(codec: Codec, spec: Any, field: Any) -> st.SearchStrategy[Any]:
    if field.name in spec.wrap:  # any finite angle, many turns
        return st.floats(-100.0, 100.0, allow_nan=False)
    lo, hi = codec.range(spec.message, field.name)
    if field.type == "bool":
        return st.booleans()
    if field.type == "int":
        return st.integers(math.ceil(lo), math.floor(hi))
    return st.floats(lo, hi, allow_nan=False)


@pytest.mark.parametrize(("dbc", "spec"), SPECS, ids=lambda c: ids(c))
@SETTINGS
@given(data=st.data())
def test_typed_round_trip(dbc: str, spec: Any, data: st.DataObject) -> None:
    codec = CODECS[dbc]
    kwargs = {f.name: data.draw(field_strategy(codec, spec, f)) for f in fields(spec.type)}
    frame = spec.type(**kwargs)
    counter = 5 if codec.protected(spec.message) else None
    decoded = codec.decode(codec.encode(frame, counter=counter, timestamp=2.5))
    assert (decoded.name, decoded.counter, decoded.timestamp) == (spec.message, counter, 2.5)
    assert decoded.crc_ok is (None if counter is None else True)
    assert type(decoded.frame) is spec.type
    message = codec.db.get_message_by_name(spec.message)
    for f in fields(spec.type):
        sent, got = kwargs[f.name], getattr(decoded.frame, f.name)
        step = message.get_signal_by_name(spec.fields[f.name]).scale
        if f.name in spec.wrap:
            assert 0.0 <= got < math.tau
            off = (got - sent) % math.tau
            assert min(off, math.tau - off) <= step / 2 * (1 + 1e-6), f.name
        elif f.type == "float":
            assert isinstance(got, float) and abs(got - sent) <= step / 2 * (1 + 1e-6), f.name
        else:
            assert got == sent and type(got) is type(sent), f.name
