r"""The sensor's own clock behind a stream's stamps: de-jittering and dropouts.

A sensor samples on its own clock; a logger stamps each sample with that time plus a
delay that varies (host stamping, USB and serial buffering: jitter of a few ms). The
model of a stream is

    stamp_i = a + b k_i + e_i,

k_i the sample index on the sensor's clock (consecutive while no sample is lost), b its
period (the rate may be off nominal), e_i the jitter. The fit:

1. b and a, two ways, each good where the other is weak:
   - from the phase: the Rayleigh periodogram R(b) = |mean_i exp(2 pi j stamp_i / b)|
     peaks at the period whatever samples are lost (a lost sample takes no phase from
     the others) and whatever the shape of the jitter (it only lowers the peak); searched
     (4 candidates per peak width, a parabola through the best three) around the median
     of the ``BASELINE``-sample intervals (never one interval), first over enough stamps
     for the peak to stand clear of the noise (:func:`_first_search`), then within +-4
     peak widths over twice as many, ..., over all of them; a from the mean phase. Weak
     when the jitter nears half a period: the peak sinks into the noise;
   - from the order: least squares of steps 2-3 over the first ``FIRST_SPAN`` stamps,
     then over twice as many, ..., over all; it uses that a host queue keeps the samples
     in order, so it holds under heavy jitter, but many lost samples bias its start;
   each is finished by steps 2-3 over the whole stream, and the fit with the smaller
   robust residual scale (to 10 %) is kept, the one with fewer holes on a tie;
2. the index: d_i = (stamp_i - a) / b - i is the number of samples lost before sample i
   plus jitter / b. A running median over ``MEDIAN_WINDOW`` samples removes bursts of
   late stamps (shorter than half the window, also when later than half a period); the
   least-squares non-decreasing fit (isotonic regression) then gives the staircase the
   losses make; rounded: k_i = i + d_i;
3. a and b by least squares of stamp against k, with samples beyond 4 robust standard
   deviations (1.4826 MAD) left out and the fit repeated; the index once more with them.

Tested (test/test_ingest_resample.py) at 76, 100 and 350 Hz with dropouts, 2 % of the
samples lost one at a time, Gaussian jitter up to 0.4 of a period, one-sided queued
delays of p99 3 ms: every sample indexed, or a few next to a hole misplaced by one
when the jitter is a large part of the period.

The de-jittered sample times are a + b k; e_i is the jitter reported; missing k are the
holes (lost or rejected samples). Times here are float64 ns relative to a reference
stamp near the recording's start (exact to well below 1 ns for a run of days).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import ndimage
from scipy.optimize import isotonic_regression

Array = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

MEDIAN_WINDOW = 21
BASELINE = 16
FIRST_SPAN = 64
MAX_FIRST_SPAN = 20000
SEARCH_POINTS = 65
MAX_SEARCH = 0.05               # relative: the period within 5 % of the intervals' median
OUTLIER_SIGMAS = 4.0


@dataclass(frozen=True)
class Hole:
    """Samples missing from a stream: ``count`` of them from sample index ``index``."""

    index: int
    count: int


@dataclass(frozen=True)
class SampleClock:
    """The fitted sensor clock of one stream."""

    origin_ns: float          # time of sample index 0 (the first kept sample)
    period_ns: float
    index: IntArray           # (M,) sample index of each kept sample, increasing, from 0
    residual_ns: Array        # (M,) stamp minus the fitted time: the jitter

    @property
    def rate_hz(self) -> float:
        return 1e9 / self.period_ns

    def times_ns(self, index: Array | IntArray | None = None) -> Array:
        """The de-jittered times of sample indices (default: the kept samples)."""
        k = self.index if index is None else index
        return self.origin_ns + self.period_ns * np.asarray(k, float)

    def holes(self) -> list[Hole]:
        step = np.diff(self.index)
        at = np.flatnonzero(step > 1)
        return [Hole(int(self.index[i] + 1), int(step[i] - 1)) for i in at]

    def jitter_s(self, q: float) -> float:
        """Percentile ``q`` of |jitter|, s."""
        return float(np.percentile(np.abs(self.residual_ns), q)) * 1e-9

    def shifted(self, offset_ns: float) -> SampleClock:
        """The same clock read ``offset_ns`` earlier (a clock offset corrected)."""
        return SampleClock(self.origin_ns - offset_ns, self.period_ns, self.index,
                           self.residual_ns)


def _index(s: Array, a: float, b: float) -> IntArray:
    i = np.arange(s.size)
    d = (s - a) / b - i
    d = ndimage.median_filter(d, size=min(MEDIAN_WINDOW, s.size), mode='nearest')
    d = np.round(isotonic_regression(d).x)
    return (i + d).astype(np.int64)


def _line(k: IntArray, s: Array) -> tuple[float, float]:
    """Robust least-squares a, b of s = a + b k."""
    x = k.astype(float)
    keep = np.ones(s.size, bool)
    a = b = 0.0
    for _ in range(3):
        xm, sm = x[keep].mean(), s[keep].mean()
        dx = x[keep] - xm
        b = float(np.dot(dx, s[keep] - sm) / np.dot(dx, dx))
        a = float(sm - b * xm)
        r = s - (a + b * x)
        centre = np.median(r[keep])
        scale = 1.4826 * np.median(np.abs(r[keep] - centre))
        new = np.abs(r - centre) <= max(OUTLIER_SIGMAS * scale, 1.0)
        if np.array_equal(new, keep):
            break
        keep = new
    return a, b


def _first_search(s: Array) -> tuple[float, int, float]:
    """Guess of b, first span and search half-width (relative) for :func:`_period`.

    The guess: the median of the ``BASELINE``-sample intervals / ``BASELINE``. Jitter e
    lowers the periodogram's peak to about exp(-2 pi^2 (e/b)^2), so the first span is long
    enough for it to stand 5 noise levels (1/sqrt(span)) clear, and the search covers 5
    standard errors of the guess."""
    n = s.size
    span = min(BASELINE, n - 1)
    dev = s[span:] - s[:-span]
    b = float(np.median(dev)) / span
    sigma = 1.4826 * float(np.median(np.abs(dev - span * b))) / np.sqrt(2)
    peak = np.exp(-2 * np.pi ** 2 * (sigma / b) ** 2)
    first = int(min(n, MAX_FIRST_SPAN, max(FIRST_SPAN, np.ceil(25 / peak ** 2))))
    guess_error = 1.8 * (sigma / b) / np.sqrt(n * span)
    return b, first, min(MAX_SEARCH, max(5 * guess_error, 4.0 / first))


def _period(s: Array) -> float:
    """The period at the peak of the Rayleigh periodogram of the stamps ``s``."""
    b, m, width = _first_search(s)
    while True:
        x = 2 * np.pi * (s[:m] - s[0])
        points = max(SEARCH_POINTS, int(np.ceil(8 * width * m)) + 1)   # 4 per peak width
        cand = b * (1 + np.linspace(-width, width, points))
        r = np.array([abs(np.mean(np.exp(1j * x / c))) for c in cand])
        j = int(np.clip(np.argmax(r), 1, cand.size - 2))
        lo, mid, hi = r[j - 1], r[j], r[j + 1]
        curv = lo - 2 * mid + hi
        b = float(cand[j] + (0.5 * (lo - hi) / curv if curv < 0 else 0.0) * (cand[1] - cand[0]))
        if m == s.size:
            return b
        width = min(MAX_SEARCH, 4.0 / m)          # the peak is about 1/m wide, relative
        m = min(s.size, 2 * m)


def _from_phase(s: Array) -> tuple[float, float]:
    """a, b from the periodogram's peak and the mean phase."""
    b = _period(s)
    a = float(s[0]) + b * float(np.angle(np.mean(np.exp(2j * np.pi * (s - s[0]) / b)))) / (
        2 * np.pi)
    return a, b


def _from_order(s: Array) -> tuple[float, float]:
    """a, b by least squares over the first ``FIRST_SPAN`` stamps, indexed from the
    median ``BASELINE``-sample interval, then over twice as many, ..., over all."""
    span = min(BASELINE, s.size - 1)
    a, b = float(s[0]), float(np.median(s[span:] - s[:-span])) / span
    m = min(s.size, FIRST_SPAN)
    while True:
        a, b = _line(_index(s[:m], a, b), s[:m])
        if m == s.size:
            return a, b
        m = min(s.size, 2 * m)


def fit_clock(stamps_ns: Array) -> SampleClock:
    """The sensor clock of a stream's increasing stamps (float ns, at least 2)."""
    s = np.asarray(stamps_ns, float)
    if s.size < 2:
        raise ValueError(f'a sample clock needs at least 2 stamps, got {s.size}')
    fits = []
    for start in (_from_phase, _from_order):
        a, b = _line(_index(s, *start(s)), s)
        k = _index(s, a, b)
        r = s - (a + b * k)
        fits.append((1.4826 * float(np.median(np.abs(r - np.median(r)))), a, b, k))
    floor = max(min(f[0] for f in fits), 1.0)
    _, a, b, k = min(fits, key=lambda f: (round(f[0] / floor, 1), int(np.sum(np.diff(f[3]) > 1))))
    a += b * float(k[0])
    k = k - k[0]
    return SampleClock(a, b, k, s - (a + b * k))
