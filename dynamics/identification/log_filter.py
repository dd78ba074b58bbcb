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

**Gaps** (:func:`split_segments`): a step of ``t`` above :data:`GAP_FACTOR` × its median step
is a dropout, not jitter: the log is split there, each segment is resampled and filtered on
its own (a spline or a filter run across the gap would invent the motion inside it), and the
rows of all segments are fitted together. The cutoff rule reads the longest segment; a segment
too short for the filter's edge trim is dropped (and listed in :attr:`Filtered.segments`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.signal import butter, filtfilt, welch

__all__ = ["Filtered", "choose_cutoff", "lowpass", "filter_log", "split_segments", "ORDER", "CUTOFF_FACTOR",
           "TORQUE_CHECK_FACTOR", "STATE_CUTOFF_FACTOR", "GAP_FACTOR", "MIN_SEGMENT_SAMPLES"]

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
#: A step of ``t`` above this many median steps splits the log into segments. Shorter dropouts
#: (up to 4 missing samples) are bridged by the spline: at the fit's cutoff (at most 0.2 f_s) a
#: cubic through them stays within the filter's band; a longer one would be invented motion.
GAP_FACTOR = 5.0
#: Samples a segment must keep after its edge trim to be used (fewer: dropped, and reported).
MIN_SEGMENT_SAMPLES = 10


def split_segments(t: np.ndarray, *, factor: float = GAP_FACTOR) -> list[tuple[int, int]]:
    """Index ranges ``[a, b)`` of ``t`` (s, increasing) between steps above ``factor`` × the
    median step (a dropout in the log); one range when there is no such step."""
    t = np.asarray(t, float)
    steps = np.diff(t)
    cut = np.flatnonzero(steps > factor * np.median(steps)) + 1
    edges = [0, *cut.tolist(), len(t)]
    return list(zip(edges[:-1], edges[1:]))


@dataclass
class Filtered:
    """A log on a uniform grid, filtered. Arrays (N, n); ``t`` (N,); ``dt`` s; ``cutoff`` Hz.

    ``keep`` selects the rows of the uniform grid that survive the edge trim (the arrays here
    are not trimmed: build further columns on the whole grid, pass them to :meth:`parallel`).
    A log of one segment has a slice; a log split at gaps an index array. ``grid_segments``
    are the grid's slices, one per segment used (each filtered on its own); ``segments``
    describes every segment of the raw log: ``t0``, ``t1`` (s), ``samples``, ``used`` and
    ``kept_s`` (s of rows fitted), and ``gaps_s`` lists the gaps between them (s).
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
    keep: slice | np.ndarray
    tau_raw: np.ndarray  # the resampled, unfiltered torque (same rows)
    grid_segments: list[slice] = field(default_factory=list)
    edge: int = 0  # grid samples trimmed at each end of each segment
    segments: list[dict] = field(default_factory=list)
    gaps_s: list[float] = field(default_factory=list)

    def parallel(self, x: np.ndarray) -> np.ndarray:
        """Columns ``x`` (N, ...) built on the whole grid, filtered like τ (segment by segment)
        and trimmed to the ``keep`` rows."""
        if isinstance(self.keep, slice):
            return lowpass(x, self.ba)[self.keep]
        e = self.edge
        return np.concatenate([lowpass(x[s], self.ba)[e:s.stop - s.start - e] for s in self.grid_segments])

    @property
    def duration_s(self) -> float:
        """Seconds of rows kept, summed over the segments used."""
        return float(sum(s["kept_s"] for s in self.segments if s["used"]))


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
    reading that lags the positions; each segment's grid ends ``max(delay, tail)`` s before
    the segment so that delays up to ``tail`` give the same grid. ``cutoff`` overrides the rule
    (Hz); ``factor`` is the rule's (:data:`CUTOFF_FACTOR` for a fit, :data:`STATE_CUTOFF_FACTOR`
    for a validation's states). A log with gaps (:func:`split_segments`) is resampled and
    filtered segment by segment. Raises ``ValueError`` if no segment is long enough.
    """
    t = np.asarray(t, float)
    dt = float(np.median(np.diff(t)))
    ranges = split_segments(t)
    end = max(delay, tail, 0.0)
    grids = []
    for a, b in ranges:
        tu = np.arange(t[a], t[b - 1] - end, dt)
        if len(tu) < 4 or b - a < 4:  # too short for a cubic spline; dropped below
            grids.append((tu[:0], np.zeros((0, q.shape[1])), np.zeros((0, tau.shape[1]))))
            continue
        qu = CubicSpline(t[a:b], q[a:b], axis=0)(tu)
        tauu = np.stack([np.interp(tu + delay, t[a:b], tau[a:b, i]) for i in range(tau.shape[1])], 1)
        grids.append((tu, qu, tauu))
    longest = max(range(len(grids)), key=lambda i: len(grids[i][0]))
    if len(grids[longest][0]) < 4:
        raise ValueError(f"log of {len(t)} samples ({t[-1] - t[0]:.3g} s) is too short to filter")
    fc, f_exc = choose_cutoff(grids[longest][1], dt, factor)
    if cutoff is not None:
        fc = float(cutoff)
    if not 0 < fc < 0.5 / dt:
        raise ValueError(f"filter cutoff {fc:g} Hz must lie in (0, {0.5 / dt:g}) Hz (the Nyquist frequency)")
    ba = butter(ORDER, fc, fs=1.0 / dt)
    e = int(round((2.0 / fc if edge is None else edge) / dt))
    need = 2 * e + MIN_SEGMENT_SAMPLES
    used = [len(g[0]) > need for g in grids]
    segs = [{"t0": float(t[a]), "t1": float(t[b - 1]), "samples": int(b - a), "used": bool(u),
             "kept_s": float((len(g[0]) - 2 * e - 1) * dt) if u else 0.0}
            for (a, b), g, u in zip(ranges, grids, used)]
    gaps = [float(t[a] - t[a - 1]) for a, _ in ranges[1:]]
    if not any(used):
        what = "log" if len(ranges) == 1 else f"longest of the log's {len(ranges)} segments (split at gaps)"
        raise ValueError(f"{what} of {len(grids[longest][0]) * dt:.2f} s is too short for a {fc:g} Hz filter "
                         f"(needs more than {need * dt:.2f} s: {2 * e * dt:.2f} s of edges and "
                         f"{MIN_SEGMENT_SAMPLES} samples)")
    parts = [g for g, u in zip(grids, used) if u]
    tu = np.concatenate([g[0] for g in parts])
    qu = np.concatenate([g[1] for g in parts])
    tauu = np.concatenate([g[2] for g in parts])
    starts = np.cumsum([0] + [len(g[0]) for g in parts])
    grid_segments = [slice(int(a), int(b)) for a, b in zip(starts[:-1], starts[1:])]
    qf = np.concatenate([lowpass(qu[s], ba) for s in grid_segments])
    qd = np.concatenate([np.gradient(qf[s], dt, axis=0) for s in grid_segments])
    qdd = np.concatenate([np.gradient(qd[s], dt, axis=0) for s in grid_segments])
    tf = np.concatenate([lowpass(tauu[s], ba) for s in grid_segments])
    if len(grid_segments) == 1:
        keep: slice | np.ndarray = slice(e, len(tu) - e)
    else:
        keep = np.concatenate([np.arange(s.start + e, s.stop - e) for s in grid_segments])
    return Filtered(tu, qf, qd, qdd, tf, dt, fc, f_exc, ba, keep, tauu, grid_segments, e, segs, gaps)
