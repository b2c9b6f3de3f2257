"""Torque-tracking metrics of a run: a plant-truth torque against the ECU's reference.

A system's evaluation picks the reference samples (which status frames, on which
clock, how long after they were sent the torque should stand) and hands them here
with the truth column they should match; :func:`torque_tracking_error` returns the
metrics a tracking criterion judges, :func:`no_tracking` the same keys for a run
without any sample to compare.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["no_tracking", "torque_tracking_error"]

_Array = npt.NDArray[np.float64]


def no_tracking(note: str) -> dict[str, Any]:
    """The tracking metrics of a run with no sample to compare.

    Parameters
    ----------
    note : str
        Why there is none (kept in the summary and in the criterion's note).

    Returns
    -------
    dict
        ``samples`` 0, ``rms_error_Nm``, ``peak_ref_Nm`` and ``rms_error_of_peak``
        None, and ``note``.
    """
    return {"samples": 0, "rms_error_Nm": None, "peak_ref_Nm": None,
            "rms_error_of_peak": None, "note": note}


def torque_tracking_error(
    t_eval: _Array, ref: _Array, t_truth: _Array, actual: _Array
) -> dict[str, Any]:
    """RMS and peak error of a truth torque against reference samples.

    Samples whose time lies outside the truth's time span are dropped; the truth
    is interpolated linearly at the others.

    Parameters
    ----------
    t_eval : ndarray
        When each reference sample should stand in the truth, on the truth's clock
        ``t_truth``, s.
    ref : ndarray
        The reference torque of each sample (same length as ``t_eval``), N·m.
    t_truth : ndarray
        Time column of the plant truth (ascending, not empty), s.
    actual : ndarray
        The truth's torque column the reference should match (same length as
        ``t_truth``), N·m.

    Returns
    -------
    dict
        ``samples`` (compared), ``rms_error_Nm`` and ``max_abs_error_Nm`` (N·m),
        ``peak_ref_Nm`` (max |ref|, N·m) and ``rms_error_of_peak`` (RMS over peak,
        None for a zero peak); when no sample lies inside the truth,
        :func:`no_tracking` with the note "no assisted sample inside the plant
        truth" (the callers' samples are those of the assisted phase).
    """
    inside = (t_eval >= t_truth[0]) & (t_eval <= t_truth[-1])
    r = ref[inside]
    if r.size == 0:
        return no_tracking("no assisted sample inside the plant truth")
    act = np.interp(t_eval[inside], t_truth, actual)
    err = act - r
    pk = float(np.max(np.abs(r)))
    rms = float(np.sqrt(np.mean(err**2)))
    return {
        "samples": int(r.size),
        "rms_error_Nm": rms,
        "max_abs_error_Nm": float(np.max(np.abs(err))),
        "peak_ref_Nm": pk,
        "rms_error_of_peak": rms / pk if pk > 0 else None,
    }
