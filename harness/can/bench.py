"""Codec timing: the compiled typed codec against cantools, measured in one run.

For each frame, one *call* is an encode followed by a decode:

* **compiled** — :meth:`Codec.encode` of the frame dataclass (range checks,
  E2E counter and CRC, ``can.Message``) then :meth:`Codec.decode` back to a
  :class:`~steer_sil.harness.can.codec.Decoded` with the frame dataclass and the
  CRC check;
* **cantools** — ``Message.encode(signals, scaling=True, strict=True)`` then
  ``Message.decode(data, decode_choices=False, scaling=True)`` of the same
  signal values (no CRC, no ``can.Message``, no dataclass: cantools' share of
  the work only).

Each figure is the median over ``repeat`` rounds of ``number`` calls, in µs per
frame; the two are measured alternately in the same run, so machine noise hits
both alike.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any

__all__ = ["BENCH_FRAMES", "bench_codec"]

BENCH_FRAMES: tuple[tuple[str, str], ...] = (("eps", "ECU_MotorCmd"), ("tractor", "AS_Status"))
"""(bundled matrix, message) of the frames measured: 8-byte E2E frames."""


def _per_call_us(fn: Callable[[], object], number: int) -> float:
    clock = time.perf_counter
    t0 = clock()
    for _ in range(number):
        fn()
    return (clock() - t0) / number * 1e6


def bench_codec(repeat: int = 7, number: int = 5000) -> dict[str, Any]:
    """Median µs per frame (encode + decode), compiled codec and cantools.

    Parameters
    ----------
    repeat : int
        Rounds per figure (the median is taken), >= 1.
    number : int
        Encode + decode calls per round, >= 1.

    Returns
    -------
    dict
        ``{"repeat": int, "number": int, "frames": {message: {"compiled_us":
        float, "cantools_us": float, "speedup": float}}, "compiled_us": float,
        "cantools_us": float}``; the top-level figures are the worst (largest)
        over the frames.

    Raises
    ------
    ValueError
        ``repeat`` or ``number`` below 1.

    Examples
    --------
    >>> r = bench_codec(repeat=1, number=10)
    >>> sorted(r["frames"]), r["compiled_us"] > 0
    (['AS_Status', 'ECU_MotorCmd'], True)
    """
    if repeat < 1 or number < 1:
        raise ValueError(f"expected repeat >= 1 and number >= 1, got {repeat} and {number}")
    from steer_sil.harness.can.codec import Codec
    from steer_sil.harness.can.frames import AutosteerStatus, MotorCmd

    samples: dict[str, Any] = {
        "ECU_MotorCmd": MotorCmd(
            ids_ref_A=12.3, iqs_ref_A=-56.7, field_angle_rad=1.2345, field_speed_rad_s=-311.5,
            enable=True,
        ),
        "AS_Status": AutosteerStatus(
            state=2, dtc=0x0102, angle_deg=-12.35, set_point_deg=10.05, input_voltage_V=-3.14
        ),
    }  # fmt: skip
    frames: dict[str, dict[str, float]] = {}
    for dbc_name, message in BENCH_FRAMES:
        codec = Codec(dbc_name)
        frame = samples[message]
        msg = codec.encode(frame, counter=5)
        signals = codec.matrix.decode(msg).signals  # the same values, E2E signals included
        cmsg = codec.db.get_message_by_name(message)

        def compiled(codec: Codec = codec, frame: Any = frame) -> object:
            return codec.decode(codec.encode(frame, counter=5))

        def reference(cmsg: Any = cmsg, signals: dict[str, Any] = signals) -> object:
            data = cmsg.encode(signals, scaling=True, strict=True)
            return cmsg.decode(data, decode_choices=False, scaling=True)

        ours, theirs = [], []
        for _ in range(repeat):
            ours.append(_per_call_us(compiled, number))
            theirs.append(_per_call_us(reference, number))
        a, b = statistics.median(ours), statistics.median(theirs)
        frames[message] = {"compiled_us": a, "cantools_us": b, "speedup": b / a}
    return {
        "repeat": repeat,
        "number": number,
        "frames": frames,
        "compiled_us": max(f["compiled_us"] for f in frames.values()),
        "cantools_us": max(f["cantools_us"] for f in frames.values()),
    }
