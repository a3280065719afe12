"""States from a recorded encoder trace by a centred smoother, for offline identification.

An identification on a window of the record may look ahead: a centred Savitzky-Golay fit
differentiates the quantised, noisy positions without the lag of a backward difference.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import savgol_filter

__all__ = ["smoothed_states"]


def smoothed_states(positions, dt: float, *, window: int = 9, order: int = 2) -> np.ndarray:
    """States from sampled encoder positions by a centred Savitzky-Golay filter.

    Parameters
    ----------
    positions : ndarray, shape (m, N+1)
        Cart position (m) and absolute angles (rad) at the sample times k dt; the
        angles may be wrapped (they are unwrapped first).
    dt : float
        Sample period (s).
    window : int
        Samples in the filter's window, odd and > ``order``. The fit is centred, so
        unlike a backward difference it has no lag; it needs the samples after each
        point, which an offline identification has.
    order : int
        Degree of the local polynomial.

    Returns
    -------
    ndarray, shape (m, 2(N+1))
        [x, th_1..th_N, x', th_1'..th_N'] smoothed, angles unwrapped (rad), rates
        in m/s and rad/s.

    Raises
    ------
    ValueError
        For a bad shape, non-finite samples, or a window that does not fit.
    """
    positions = np.array(positions, dtype=float)
    if positions.ndim != 2 or positions.shape[1] < 2:
        raise ValueError(f"positions must have shape (m, N+1) with N >= 1, got {positions.shape}")
    if not np.all(np.isfinite(positions)):
        raise ValueError("positions must be finite")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt}")
    window, order = int(window), int(order)
    if window % 2 == 0 or window <= order or order < 1:
        raise ValueError(f"window must be odd and larger than order >= 1, got {window} and {order}")
    if positions.shape[0] < window:
        raise ValueError(f"{positions.shape[0]} samples are fewer than the window of {window}")
    positions[:, 1:] = np.unwrap(positions[:, 1:], axis=0)
    smooth = savgol_filter(positions, window, order, axis=0, mode="interp")
    rates = savgol_filter(positions, window, order, deriv=1, delta=dt, axis=0, mode="interp")
    return np.hstack([smooth, rates])
