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
from collections.abc import Callable, Sequence
from typing import Any

from steer_sil.harness.can.codec import Codec

__all__ = ["bench_codec"]


def _per_call_us(fn: Callable[[], object], number: int) -> float:
    clock = time.perf_counter
    t0 = clock()
    for _ in range(number):
        fn()
    return (clock() - t0) / number * 1e6


def bench_codec(samples: Sequence[tuple[Codec, object]], repeat: int = 7,
                number: int = 5000) -> dict[str, Any]:
    """Median µs per frame (encode + decode), compiled codec and cantools.

    Parameters
    ----------
    samples : sequence of (Codec, frame)
        The frames measured, each with a codec that carries it (E2E frames are
        encoded with counter 5).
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
    >>> from steer_sil.harness import systems
    >>> from steer_sil.harness.can.sil import SilAck
    >>> codec = systems.codec_for(systems.get("eps"))
    >>> r = bench_codec([(codec, SilAck(tick=7))], repeat=1, number=10)
    >>> sorted(r["frames"]), r["compiled_us"] > 0
    (['SIL_Ack'], True)
    """
    if repeat < 1 or number < 1:
        raise ValueError(f"expected repeat >= 1 and number >= 1, got {repeat} and {number}")
    frames: dict[str, dict[str, float]] = {}
    for codec, frame in samples:
        message = codec.message_name(type(frame))
        counter = 5 if codec.protected(message) else None
        msg = codec.encode(frame, counter=counter)
        signals = codec.matrix.decode(msg).signals  # the same values, E2E signals included
        cmsg = codec.db.get_message_by_name(message)

        def compiled(codec: Codec = codec, frame: Any = frame, counter: Any = counter) -> object:
            return codec.decode(codec.encode(frame, counter=counter))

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
