"""Band x phase gap tests (Holm) on constructed residuals, and the blind suite's truth
forms (no simulation)."""
import numpy as np
import pytest

from ntv_gap import blind
from ntv_gap import residuals as rs
from ntv_sim import vehicle

N, RATE = 1000, 100.0
# the phases of a slalom, in turn (no straight between its turns)
SLALOM = [rs.PHASES.index(p) for p in ('lead_in', 'turn_left', 'transition', 'turn_right',
                                       'lead_out')]


def block(measured, mc=None):
    s = len(rs.SIGNALS)
    phase = np.repeat(SLALOM, N // len(SLALOM))
    return rs.Block('x', measured, np.zeros((N, s)), np.ones((N // 2 + 1, s)), phase,
                    np.zeros(N), np.zeros(N), RATE, mc)


def white(seed):
    return np.random.default_rng(seed).normal(size=(N, len(rs.SIGNALS)))


@pytest.mark.parametrize('use_mc', [False, True])
def test_null_has_no_cell_beyond(use_mc):
    blocks = [block(white(k), white(100 + k) if use_mc else None) for k in range(4)]
    out = rs.cell_tests(blocks)
    assert out['tests'] == 4 * len(SLALOM) * (1 + len(rs.SIGNALS))     # phases with samples
    assert out['beyond'] == 0 and not out['gap']
    # the cell statistics are calibrated: median p near 0.5
    assert 0.3 < np.median([c['p'] for c in out['cells']]) < 0.7


@pytest.mark.parametrize('use_mc', [False, True])
def test_transient_in_one_phase_and_band_is_found(use_mc):
    blocks = [block(white(k), white(100 + k) if use_mc else None) for k in range(4)]
    t = np.arange(N) / RATE
    j = rs.SIGNALS.index('accel_y_m_b1')
    # a 4 Hz burst in the transition phase only: + 0.4 % of the total power
    burst = np.where(blocks[0].phase == rs.PHASES.index('transition'),
                     1.2 * np.sin(2 * np.pi * 4.0 * t), 0.0)
    blocks[0].measured[:, j] += burst
    total = sum(rs.chi2(b.z_residual()) for b in blocks) / sum(b.z_residual().size
                                                                for b in blocks)
    assert total < 1.05                     # invisible in the average
    out = rs.cell_tests(blocks)
    assert out['gap']
    top = out['cells_beyond'][0]
    assert top['phase'] == 'transition' and top['band'] == '2-8_hz'


def test_two_track_road_level_and_coherence():
    prof = blind.two_track_road(64e-6, 3, 1.5, length_m=4000.0, coherence_corner=0.3)
    s = np.linspace(0, 3900, 100000)
    n = np.linspace(0.02, 10, 100000)
    g = 64e-6 * (n / 0.1) ** -2
    var = np.trapezoid(g, n)
    assert np.var(prof(s, 'W2')) == pytest.approx(var, rel=0.35)
    # the tracks' correlation: the coherence gamma(n) = 1 / (1 + (n / 0.3)^2) averaged
    # over the PSD (0.87 here); the difference (the roll input) keeps the short waves
    rho = np.trapezoid(g / (1 + (n / 0.3) ** 2), n) / var
    assert np.corrcoef(prof(s, 'W2'), prof(s, 'W3'))[0, 1] == pytest.approx(rho, abs=0.08)


def test_stribeck_plugin_opposes_strut_motion():
    model = vehicle.load().model
    f = blind.stribeck_plugin(model, 100.0)
    q = model.q0.copy()
    assert np.allclose(f(0.0, q, np.zeros(q.size)), 0.0)
    qd = np.zeros(q.size)
    qd[1::3] = 0.0
    b = int(model.sp_b[1, 1])
    qd[3 * b + 1] = 0.05            # one strut end moving: friction does negative power
    gen = f(0.0, q, qd)
    assert float(gen @ qd) < 0
    # static peak above the Coulomb level at low speed, Coulomb level at high speed
    slow, fast = qd * (blind.STRIBECK[1] / 0.05), qd * 10
    assert abs(f(0.0, q, slow) @ slow) / np.linalg.norm(slow) > abs(f(0.0, q, fast) @ fast) \
        / np.linalg.norm(fast)


def test_magnitudes_follow_thresholds():
    rng = np.random.default_rng(0)
    for name, thr in blind.THRESHOLDS_TYPICALS.items():
        from ntv_sim import effects as fx
        e = fx.LIBRARY[name]
        p = blind.truth_params(name, 'low', rng)
        for par in e.params:
            if par.name not in p:       # the road's coherence: a function in the truth
                continue
            mag = abs(p[par.name]) / par.typical
            assert mag <= 2.0 * thr * 1.2 + 1e-12


def test_quantised_staircase_cell_has_fewer_dof():
    # a static phase of a quantised orientation: a slow error crossing the steps gives a
    # handful of step edges, whose high-band power varies far more between realisations
    # than chi^2 with the Gaussian dof says; the cell's dof follow its kurtosis
    j = rs.SIGNALS.index('roll_m_b1')

    def staircase(seed):
        rng = np.random.default_rng(seed)
        x = white(seed)
        slow = np.cumsum(rng.normal(size=N)) * 0.5
        x[:N // 5, j] = 3.0 * np.round(slow[:N // 5] / 3.0)          # lead-in only
        return x
    blocks = [block(staircase(r), staircase(1000 + r)) for r in range(4)]
    dof = {(c['band'], c['phase'], c['signal']): c['dof']
           for c in rs.cell_tests(blocks)['cells_per_signal']}
    assert dof[('>8_hz', 'lead_in', 'roll_m_b1')] < 0.5 * dof[('>8_hz', 'lead_in', 'roll_m_b2')]
    # elsewhere the signal is white: Gaussian dof
    assert dof[('>8_hz', 'turn_right', 'roll_m_b1')] == pytest.approx(
        dof[('>8_hz', 'turn_right', 'roll_m_b2')], rel=0.3)
