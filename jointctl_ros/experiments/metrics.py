"""Response metrics computed from recorded arrays: pure functions, no ROS."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

# Conventions: ``t`` has shape (m,) [s]; an error signal ``e`` has shape (m,) for one joint
# or (m, n) for n joints (one column per joint). Multi-joint functions return one value per
# joint, shape (n,). Errors are e = q_d − q [rad].


def _columns(e: npt.ArrayLike) -> np.ndarray:
    arr = np.asarray(e, dtype=float)
    if arr.ndim == 1:
        return arr[:, None]
    if arr.ndim != 2:
        raise ValueError(f"an error signal must have shape (m,) or (m, n), got {arr.shape}")
    return arr


def _check_time(t: npt.ArrayLike, m: int) -> np.ndarray:
    ts = np.asarray(t, dtype=float)
    if ts.shape != (m,):
        raise ValueError(f"t must have shape ({m},) to match the signal, got {ts.shape}")
    if m and np.any(np.diff(ts) <= 0):
        raise ValueError("t must be strictly increasing")
    return ts


def settling_time(
    t: npt.ArrayLike, e: npt.ArrayLike, band: float = 0.02, e0: npt.ArrayLike | None = None
) -> np.ndarray:
    """Time [s] from t[0] after which |e| stays within ``band``·|e0|, per joint.

    ``e0`` defaults to the first sample. 0 when the signal starts and stays inside the
    band; ``inf`` when it is still outside at the last sample (it never settled in the
    window). Joints with e0 = 0 have no band and give NaN.
    """
    cols = _columns(e)
    ts = _check_time(t, cols.shape[0])
    start = cols[0] if e0 is None else np.broadcast_to(np.asarray(e0, float), cols.shape[1])
    out = np.empty(cols.shape[1])
    for j in range(cols.shape[1]):
        limit = band * abs(start[j])
        if limit == 0.0:
            out[j] = math.nan
            continue
        outside = np.flatnonzero(np.abs(cols[:, j]) > limit)
        if outside.size == 0:
            out[j] = 0.0
        elif outside[-1] == cols.shape[0] - 1:
            out[j] = math.inf
        else:
            # Settled at the first sample after the last excursion.
            out[j] = ts[outside[-1] + 1] - ts[0]
    return out


def overshoot(e: npt.ArrayLike, e0: npt.ArrayLike | None = None) -> np.ndarray:
    """Fractional overshoot of an error decaying from e0 to 0, per joint.

    The largest excursion past zero, on the opposite side of e0, divided by |e0|; 0 when
    the error never crosses zero. Joints with e0 = 0 give NaN.
    """
    cols = _columns(e)
    start = cols[0] if e0 is None else np.broadcast_to(np.asarray(e0, float), cols.shape[1])
    out = np.empty(cols.shape[1])
    for j in range(cols.shape[1]):
        if start[j] == 0.0:
            out[j] = math.nan
            continue
        past = -np.sign(start[j]) * cols[:, j]
        out[j] = max(float(past.max()), 0.0) / abs(start[j])
    return out


def rms(e: npt.ArrayLike) -> np.ndarray:
    """Root mean square per joint, shape (n,) (same units as ``e``)."""
    cols = _columns(e)
    if cols.shape[0] == 0:
        raise ValueError("rms of an empty signal")
    return np.sqrt(np.mean(cols * cols, axis=0))


def max_abs(e: npt.ArrayLike) -> np.ndarray:
    """Largest magnitude per joint, shape (n,)."""
    cols = _columns(e)
    if cols.shape[0] == 0:
        raise ValueError("max_abs of an empty signal")
    return np.max(np.abs(cols), axis=0)


def final_value(t: npt.ArrayLike, x: npt.ArrayLike, tail: float) -> np.ndarray:
    """Mean of the last ``tail`` seconds of a signal, per joint (a steady-state value)."""
    cols = _columns(x)
    ts = _check_time(t, cols.shape[0])
    if cols.shape[0] == 0:
        raise ValueError("final_value of an empty signal")
    mask = ts >= ts[-1] - tail
    return cols[mask].mean(axis=0)


def rms_norm(e: npt.ArrayLike) -> float:
    """RMS over time of the Euclidean norm across joints: √(mean_k ‖e_k‖²)."""
    cols = _columns(e)
    if cols.shape[0] == 0:
        raise ValueError("rms_norm of an empty signal")
    return float(np.sqrt(np.mean(np.sum(cols * cols, axis=1))))


def max_deviation(
    measured: npt.ArrayLike, expected: npt.ArrayLike, scale: npt.ArrayLike
) -> np.ndarray:
    """max_k |measured − expected| / |scale| per joint (e.g. scale = the initial error)."""
    a, b = _columns(measured), _columns(expected)
    if a.shape != b.shape:
        raise ValueError(f"measured {a.shape} and expected {b.shape} differ in shape")
    s = np.abs(np.broadcast_to(np.asarray(scale, float), a.shape[1]))
    return np.max(np.abs(a - b), axis=0) / s


def largest_increase(v: npt.ArrayLike) -> float:
    """Largest rise max_{i<j} (v_j − v_i) of a sequence; 0 for a non-increasing one.

    Tests "V is non-increasing" with a tolerance: compare the result with the noise level.
    """
    arr = np.asarray(v, dtype=float)
    if arr.ndim != 1:
        raise ValueError(f"v must be one-dimensional, got shape {arr.shape}")
    if arr.size < 2:
        return 0.0
    running_min = np.minimum.accumulate(arr)
    return float(max(np.max(arr - running_min), 0.0))


def relative_error(measured: npt.ArrayLike, predicted: npt.ArrayLike) -> float:
    """‖measured − predicted‖ / ‖predicted‖ (Euclidean norms over the vector)."""
    m = np.asarray(measured, dtype=float)
    p = np.asarray(predicted, dtype=float)
    if m.shape != p.shape:
        raise ValueError(f"measured {m.shape} and predicted {p.shape} differ in shape")
    norm = float(np.linalg.norm(p))
    if norm == 0.0:
        raise ValueError("relative error to a zero prediction is undefined")
    return float(np.linalg.norm(m - p)) / norm
