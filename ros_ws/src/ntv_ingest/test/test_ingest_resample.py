"""The conditioning steps on their own: the sensor clock fit, the resampling onto the
100 Hz grid (its measured error, the numbers in ntv_ingest/resample.py), the anti-alias
filter, quaternion sign continuity, the stamp-order rule, the IMU clock offset."""
import numpy as np
import pytest

from ntv_ingest import clock_offset, resample
from ntv_ingest.samples import increasing
from ntv_ingest.timing import fit_clock

GRID_NS = np.arange(999) * 1e7            # 100 Hz, 0 .. 9.98 s
INTERIOR = slice(50, -50)                 # 0.5 s off the ends (the filter's edges)


def tone_error(rate_hz: float, f_hz: float, jitter_ns: float = 0.0) -> float:
    """RMS error, relative to the tone's RMS, of a tone resampled from ``rate_hz``."""
    t = np.arange(int(10 * rate_hz) + 1) / rate_hz
    stamps = t * 1e9 + np.random.default_rng(3).normal(0, jitter_ns, t.size)
    clock = fit_clock(stamps)
    y = resample.to_grid(clock, np.sin(2 * np.pi * f_hz * t)[:, None], GRID_NS, 100.0)[:, 0]
    e = (y - np.sin(2 * np.pi * f_hz * GRID_NS * 1e-9))[INTERIOR]
    return float(np.sqrt(np.mean(e ** 2)) / np.sqrt(0.5))


@pytest.mark.parametrize('rate_hz, bound', [(76.0, 1.5e-3), (100.3, 5e-4), (102.0, 5e-4),
                                            (350.0, 1e-5)])
def test_the_top_of_the_slalom_band_survives_resampling(rate_hz, bound):
    # 10 Hz, the top of the band the estimator and the diagnosis read (measured with the
    # windowed sinc: 8e-9, 2e-8, 2e-8, 3e-9; the bounds are the cubic spline's, which it
    # replaced: 9.4e-4, 3.0e-4, 2.7e-4, 2.0e-6); at 2 Hz the errors are below 2e-6
    assert tone_error(rate_hz, 10.0) < bound
    assert tone_error(rate_hz, 2.0) < 2e-6


@pytest.mark.parametrize('f_hz', [25.0, 35.0, 44.0])
def test_the_band_the_diagnosis_reads_survives_resampling(f_hz):
    # The gap diagnosis reads the vertical specific force up to the grid's Nyquist
    # frequency (a rough road's power lies at 2-50 Hz). From a 99.5 Hz sensor (0.5 % slow)
    # a tone comes out right to 1e-4 up to 90 % of Nyquist (measured: 25 Hz 2e-8, 35 Hz
    # 1e-8, 44 Hz 7e-8); the cubic spline it replaced was off by 2.0 %, 12 % and 42 %.
    assert tone_error(99.5, f_hz) < 1e-4


def test_jitter_is_removed_before_resampling():
    # 1.2 ms rms stamp jitter (p99 about 3 ms) on a 102 Hz sensor: taken as sample times
    # the stamps would err by 2 pi 10 Hz x 1.2 ms = 7.5 % at 10 Hz
    assert tone_error(102.0, 10.0, jitter_ns=1.2e6) < 5e-3


def test_antialias_filter_removes_what_would_fold_into_the_band():
    # a 130 Hz tone sampled at 350 Hz folds to 30 Hz on a 100 Hz grid without the filter
    t = np.arange(3501) / 350.0
    clock = fit_clock(t * 1e9)
    x = np.sin(2 * np.pi * 130.0 * t)[:, None]
    y = resample.to_grid(clock, x, GRID_NS, 100.0)[INTERIOR, 0]
    assert np.sqrt(np.mean(y ** 2)) < 1e-3 * np.sqrt(0.5)          # -60 dB


@pytest.mark.parametrize('rate_hz, sigma_ns, misplaced', [
    (100.0001, 0.0, 0), (350.0, 5e5, 0), (76.0, 1.5e6, 0),
    (100.0, 2.0e6, 1),            # p99 |jitter| 5 ms: half a period, ambiguous at a hole
    (350.0, 1.2e6, 10)])          # p99 |jitter| 3 ms: a period; a few misplaced by one
def test_sensor_clock_fit_recovers_the_samples_and_the_holes(rate_hz, sigma_ns, misplaced):
    k = np.delete(np.arange(3000), np.r_[1200:1205, 2000])          # 5 lost, then 1
    true_ns = 1.0e9 / rate_hz * k
    stamps = np.round(true_ns + np.random.default_rng(5).normal(0, sigma_ns, k.size))
    c = fit_clock(stamps - stamps[0])
    wrong = np.flatnonzero(c.index != k)
    assert wrong.size <= misplaced and np.all(np.abs(c.index - k) <= 1)
    assert sum(h.count for h in c.holes()) == 6
    # the line fit's own error: sigma sqrt(12) / (N^1.5 period), 4e-6 at 350 Hz, 0.5 ms
    assert c.rate_hz == pytest.approx(rate_hz, rel=3e-5)
    err = c.times_ns() + stamps[0] - true_ns
    assert np.std(err[c.index == k]) < 0.1 * max(sigma_ns, 1.0) + 1.0


@pytest.mark.parametrize('rate_hz', [350.0, 100.0, 76.0])
@pytest.mark.parametrize('case', ['2% lost one at a time', 'queued delays'])
def test_sensor_clock_fit_many_losses_and_queued_delays(rate_hz, case):
    rng = np.random.default_rng(8)
    if case == '2% lost one at a time':       # no jitter: every interval is 1 or 2 periods
        k = np.sort(rng.choice(3500, 3430, replace=False))
        stamps = np.round(1e9 / rate_hz * k)
    else:                     # host queue, p99 delay 3 ms: late samples bunch up, in order
        k = np.delete(np.arange(3500), np.r_[1200:1205, 2000])
        stamps = np.maximum.accumulate(1e9 / rate_hz * k + rng.exponential(0.65e6, k.size))
    c = fit_clock(stamps - stamps[0])
    assert np.sum(c.index != k - k[0]) <= 2
    assert c.rate_hz == pytest.approx(rate_hz, rel=3e-5)


def test_quaternion_signs_do_not_matter():
    t = np.arange(1001) / 100.3
    clock = fit_clock(t * 1e9)
    half = 0.1 * np.sin(2 * np.pi * 0.5 * t)
    q = np.column_stack([np.sin(half), 0 * t, 0 * t, np.cos(half)])
    flipped = q * np.where(np.arange(t.size) % 3 == 0, -1.0, 1.0)[:, None]
    a = resample.to_grid(clock, q, GRID_NS, 100.0, quaternion=slice(0, 4))
    b = resample.to_grid(clock, flipped, GRID_NS, 100.0, quaternion=slice(0, 4))
    assert np.abs(np.abs(np.einsum('ij,ij->i', a, b)) - 1).max() < 1e-12


def test_one_stamp_in_the_future_costs_one_sample():
    stamps = np.arange(100, dtype=np.int64) * 10
    stamps[40] += 10_000
    stamps[60] = stamps[59]
    keep = increasing(stamps)
    assert np.flatnonzero(~keep).tolist() in ([40, 59], [40, 60])


def test_clock_offset_of_a_common_broadband_signal():
    rng = np.random.default_rng(11)
    n, rate, lag = 2000, 100.0, 2.37                      # 23.7 ms
    f = np.fft.rfftfreq(4 * n, 1 / rate)
    spec = (rng.normal(size=f.size) + 1j * rng.normal(size=f.size)) * (f < 15)
    base = np.fft.irfft(spec)
    t = np.arange(n) + n
    x = np.interp(t, np.arange(base.size), base)
    y = np.interp(t - lag, np.arange(base.size), base)
    common = np.column_stack
    o = clock_offset.estimate(common([x, x]), common([y, y]), rate)
    assert o.identifiable and o.corrected
    assert o.offset_s == pytest.approx(lag / rate, abs=5e-4)
    noise = rng.normal(size=(n, 2))
    o = clock_offset.estimate(noise, rng.normal(size=(n, 2)), rate)
    assert not o.identifiable and 'no common signal' in o.note
