"""Zero-phase filtering of a robot log: q̇ and q̈ from positions, and the cutoff rule.

A log's samples may jitter; the filter needs a uniform grid, so the log is first resampled
at its median step (positions by a cubic spline through the quantised samples, torque
linearly). Then a Butterworth low-pass (order 4) runs forwards and backwards
(``scipy.signal.filtfilt``: zero phase, effective order 8) over positions and torque, and
``q̇``, ``q̈`` are central differences of the filtered positions. Whatever else enters the
fit (the regressor's columns, the friction columns) is built from the filtered states and
then passed through the **same** filter (parallel filtering, :func:`lowpass`), so both sides
of ``τ = W π`` see the same transfer function.

**Cutoff rule** (:func:`choose_cutoff`): ``f_c = 8 f_exc``, where ``f_exc`` is the frequency
below which 99.5 % of the power of the (detrended) joint positions lies, the largest over
the joints — for a Fourier excitation that is its highest harmonic. It is clipped to
``[1 Hz, 0.2 f_s]``. The arm's real motion holds more than its reference's band: the tracking
loop answers every friction reversal with a transient of a few Hz. A filter at 3 × the band
(the factor this rule had before) cut that content out of the states the regressor is
built from; the regressor being nonlinear in them (velocity products, the sign of q̇, the
pose), filtering its columns afterwards does not give it back, and the inertial fit was biased: on the
development robots 1-8 the base parameters came out 1.2-3.5 × further from the robot's at 3 ×
than at 8 ×, and the held-out low-frequency torque error up to 3.5 × larger
(``python -m bench.identify_diagnose``, docs/identify.md). Above ~10 × the
encoder's 4096-tick quantisation shows in q̈ instead. ``edge`` seconds at each end (default
``2 / f_c``) are dropped after filtering: there filtfilt's start-up transients live.
The held-out torque check uses the narrower :data:`TORQUE_CHECK_FACTOR` and a validation's
states the :data:`STATE_CUTOFF_FACTOR`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.signal import butter, filtfilt, welch

__all__ = ["Filtered", "choose_cutoff", "lowpass", "filter_log", "ORDER", "CUTOFF_FACTOR", "TORQUE_CHECK_FACTOR",
           "STATE_CUTOFF_FACTOR"]

ORDER = 4  # Butterworth order (filtfilt doubles it)
POWER_FRACTION = 0.995
CUTOFF_FACTOR = 8.0
#: Cutoff factor of the held-out torque check (``validation.torque_nrmse``): the excitation band
#: with margin (a 4th-order Butterworth at 3x passes it within 0.03 %, through filtfilt 0.06 %),
#: so that the measured torque's white noise above it is not counted as model error.
TORQUE_CHECK_FACTOR = 3.0
#: Cutoff factor of the *state* filter of a validation (the open loop's start state and the
#: trajectory it is compared with): wider than the fit's, because the arm's real motion holds
#: more than its reference's band (the tracking loop's response to each friction reversal), and
#: a 3x filter leaves errors of 0.01-0.08 rad/s in the start velocity; above ~10x the encoder's
#: quantisation shows in q-dot instead (docs/identify.md, "Validation").
STATE_CUTOFF_FACTOR = 8.0


@dataclass
class Filtered:
    """A log on a uniform grid, filtered. Arrays (N, n); ``t`` (N,); ``dt`` s; ``cutoff`` Hz.

    ``keep`` is the slice of the uniform grid that survives the edge trim (the arrays here
    are not trimmed: build further columns on the whole grid, :func:`lowpass` them with
    ``ba``, then take ``[keep]``).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    dt: float
    cutoff: float
    excitation_hz: float
    ba: tuple[np.ndarray, np.ndarray]
    keep: slice
    tau_raw: np.ndarray  # the resampled, unfiltered torque (same rows)

    def parallel(self, x: np.ndarray) -> np.ndarray:
        """Columns ``x`` (N, ...) built on the whole grid, filtered like τ and trimmed."""
        return lowpass(x, self.ba)[self.keep]


def choose_cutoff(q: np.ndarray, dt: float, factor: float = CUTOFF_FACTOR) -> tuple[float, float]:
    """``(f_c, f_exc)`` in Hz by the rule of the module docstring (``f_c = factor × f_exc``,
    clipped); ``q`` (N, n) uniform."""
    fs = 1.0 / dt
    nper = int(min(len(q), max(256, 60 * fs)))
    f, P = welch(q - q.mean(0), fs=fs, nperseg=nper, axis=0, detrend="linear")
    c = np.cumsum(P, axis=0)
    c = c / np.maximum(c[-1], 1e-300)
    f_exc = float(max(f[np.argmax(c[:, i] >= POWER_FRACTION)] for i in range(q.shape[1])))
    fc = float(np.clip(factor * f_exc, 1.0, 0.2 * fs))
    return fc, f_exc


def lowpass(x: np.ndarray, ba: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """The zero-phase filter along axis 0 of ``x`` (any trailing shape)."""
    b, a = ba
    return filtfilt(b, a, x, axis=0, padtype="odd", padlen=min(3 * max(len(a), len(b)) * 20, len(x) - 1))


def filter_log(t: np.ndarray, q: np.ndarray, tau: np.ndarray, *, cutoff: float | None = None,
               edge: float | None = None, delay: float = 0.0, tail: float = 0.0,
               factor: float = CUTOFF_FACTOR) -> Filtered:
    """Resample, filter and differentiate a log (see the module docstring).

    ``delay`` (s) shifts the torque earlier, ``τ(t) ← τ_log(t + delay)``, for a torque
    reading that lags the positions; the grid ends ``max(delay, tail)`` s before the log so
    that delays up to ``tail`` give the same grid. ``cutoff`` overrides the rule (Hz); ``factor``
    is the rule's (:data:`CUTOFF_FACTOR` for a fit, :data:`STATE_CUTOFF_FACTOR` for a
    validation's states).
    """
    t = np.asarray(t, float)
    dt = float(np.median(np.diff(t)))
    tu = np.arange(t[0], t[-1] - max(delay, tail, 0.0), dt)
    qu = CubicSpline(t, q, axis=0)(tu)
    tauu = np.stack([np.interp(tu + delay, t, tau[:, i]) for i in range(tau.shape[1])], 1)
    fc, f_exc = choose_cutoff(qu, dt, factor)
    if cutoff is not None:
        fc = float(cutoff)
    if not 0 < fc < 0.5 / dt:
        raise ValueError(f"filter cutoff {fc:g} Hz must lie in (0, {0.5 / dt:g}) Hz (the Nyquist frequency)")
    ba = butter(ORDER, fc, fs=1.0 / dt)
    qf = lowpass(qu, ba)
    qd = np.gradient(qf, dt, axis=0)
    qdd = np.gradient(qd, dt, axis=0)
    tf = lowpass(tauu, ba)
    e = int(round((2.0 / fc if edge is None else edge) / dt))
    if len(tu) <= 2 * e + 10:
        raise ValueError(f"log of {len(tu) * dt:.2f} s is too short for a {fc:g} Hz filter "
                         f"(needs more than {2 * e * dt:.1f} s)")
    keep = slice(e, len(tu) - e)
    return Filtered(tu, qf, qd, qdd, tf, dt, fc, f_exc, ba, keep, tauu)
