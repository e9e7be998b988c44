"""The null model (nominal within its stated tolerance) and the materiality of the
per-run parameter disagreement, on constructed data (no simulation)."""
from dataclasses import replace

import numpy as np

from ntv_gap import null_model as nm
from ntv_gap import residuals as rs
from ntv_gap import verdict as vd
from ntv_gap.candidates import Chi2Change, Fit
from ntv_sim import vehicle

N, RATE, SIG = 1000, 100.0, 0.003
# the phases of a slalom, in turn (no straight between its turns)
SLALOM = [rs.PHASES.index(p) for p in ('lead_in', 'turn_left', 'transition', 'turn_right',
                                       'lead_out')]
SPEC = vehicle.load().sensors


def block(measured, mc):
    s = len(rs.SIGNALS)
    phase = np.repeat(SLALOM, N // len(SLALOM))
    return rs.Block('x', measured, np.zeros((N, s)), np.full((N // 2 + 1, s), SIG ** 2),
                    phase, np.zeros(N), np.zeros(N), RATE, mc)


def white(seed):
    return SIG * np.random.default_rng(seed).normal(size=(N, len(rs.SIGNALS)))


def test_bias_drift_within_tolerance_is_not_a_gap():
    j = rs.SIGNALS.index('accel_y_m_b1')
    u = np.linspace(-1, 1, N)
    blocks = []
    for k in range(4):
        m = white(k)
        m[:, j] += 0.01 * (k + 1) / 4 * u           # in-run drift, 0.01 m/s^2 at most
        blocks.append(block(m, white(100 + k)))
    assert rs.cell_tests(blocks)['beyond'] > 0       # the exact-nominal floor flags it
    # within the stated tolerance
    assert nm.null_cells(blocks, nm.refit(blocks, None, SPEC))['beyond'] == 0


def test_localised_burst_survives_the_tolerance_refit():
    j = rs.SIGNALS.index('accel_y_m_b1')
    t = np.arange(N) / RATE
    blocks = []
    for k in range(4):
        m = white(k)
        win = np.repeat(SLALOM, N // len(SLALOM)) == rs.PHASES.index('transition')
        m[win, j] += 0.01 * np.sin(2 * np.pi * 4.0 * t[win])
        blocks.append(block(m, white(100 + k)))
    assert nm.null_cells(blocks, nm.refit(blocks, None, SPEC))['beyond'] > 0


def make_fit(effect, delta, dnorm, homo=0.5, het=float('inf'), shrink=0.9):
    bins, before = 1000, 2000.0
    chi2 = Chi2Change(before, bins * (1 + (before / bins - 1) * (1 - shrink) ** 2), bins)
    return Fit(effect=effect, params={'p': 1.0}, ci90={'p': [0.5, 1.5]}, stochastic=False,
               k=1, fit_chi2=chi2, hold_chi2=chi2, delta_hold=delta,
               z_hold=delta / (2 * dnorm), hold_d_norm=dnorm, homogeneity_p=homo,
               heterogeneity=het, screened_out=False, sims=2, rms_by_signal={}, fit_pred=[],
               hold_pred=[np.zeros((4, 10))])


def test_verdict_none_when_tolerance_refit_removes_the_cells():
    f = make_fit('accel_bias', delta=-5.0, dnorm=3.0)
    cells = {'beyond': 1, 'alpha_familywise': 1e-3, 'gap': True}
    assert vd.decide([f], -0.1, [], [], gap_cells=cells).effect == 'unexplained'
    v = vd.decide([f], -0.1, [], [], gap_cells=cells,
                  null_cells={'beyond': 0, 'alpha_familywise': 1e-3, 'gap': False})
    assert v.effect == 'none'
    v = vd.decide([f], -0.1, [], [], gap_cells=cells,
                  null_cells={'beyond': 2, 'alpha_familywise': 1e-3, 'gap': True})
    assert v.effect == 'unexplained'


def test_precise_but_immaterial_disagreement_is_homogeneous_enough():
    # p tiny because the per-run estimates are very precise, but run-specific parameters
    # would remove only 1 % more than the shared one
    f = make_fit('pot_offset', delta=600.0, dnorm=20.0, homo=1e-200, het=0.01, shrink=0.6)
    assert vd.decide([f], 1.0, [], []).effect == 'pot_offset'


def test_material_disagreement_is_unexplained_unless_it_transfers():
    g = make_fit('driver_lean', delta=600.0, dnorm=20.0, homo=1e-200, het=0.3, shrink=0.6)
    v = vd.decide([g], 1.0, [], [])
    assert (v.effect, v.partial) == ('unexplained', 'driver_lean')
    # the shared parameter predicts the held-out run (another speed): named, with a warning
    h = make_fit('joint_friction', delta=600.0, dnorm=20.0, homo=1e-200, het=0.3, shrink=0.95)
    v = vd.decide([h], 1.0, [], [])
    assert v.effect == 'joint_friction' and 'form warning' in v.reason


def test_random_candidate_must_explain_the_cells_where_they_are():
    f = replace(make_fit('road_roughness', delta=600.0, dnorm=20.0), stochastic=True)
    null = {'beyond': 6, 'alpha_familywise': 1e-3, 'gap': True}
    cell = {'band': '2-8_hz', 'phase': 'transition', 'signal': 'all', 'ratio': 3.0}
    f = replace(f, cells_with_it={'beyond': 1, 'cells_beyond': [cell]})  # a stray cell: explained
    assert vd.decide([f], 1.0, [], [], null_cells=null).effect == 'road_roughness'
    f = replace(f, cells_with_it={'beyond': 5, 'cells_beyond': [cell]})  # a localised gap
    v = vd.decide([f], 1.0, [], [], null_cells=null)
    assert (v.effect, v.partial) == ('unexplained', 'road_roughness')
    assert 'transition' in v.reason


def test_random_candidate_is_no_gap_where_the_residual_is_within_the_floor():
    # a spectral z of 15 with no cell beyond the floor and 3 % excess power: no gap, nor
    # with one cell beyond the exact-nominal floor that the tolerance re-fit removes; the
    # same fit where one cell stays beyond it, or where the excess is 0.2: the road
    f = replace(make_fit('road_roughness', delta=600.0, dnorm=20.0, shrink=1.0),
                stochastic=True)
    none = {'beyond': 0, 'alpha_familywise': 1e-3, 'gap': False}
    one = {'beyond': 1, 'alpha_familywise': 1e-3, 'gap': True}
    v = vd.decide([f], 0.03, [], [], gap_cells=none, null_cells=none)
    assert (v.effect, v.partial, v.effects) == ('none', 'road_roughness', [])
    v = vd.decide([f], 0.03, [], [], gap_cells=one, null_cells=none)
    assert (v.effect, v.partial) == ('none', 'road_roughness')
    assert 'none after re-fitting the nominal model' in v.reason
    assert vd.decide([f], 0.03, [], [], gap_cells=one, null_cells=one).effect == \
        'road_roughness'
    assert vd.decide([f], 0.2, [], [], gap_cells=none, null_cells=none).effect == \
        'road_roughness'
    # a deterministic candidate at the same z is a waveform matched on the held-out runs
    g = make_fit('pot_offset', delta=600.0, dnorm=20.0, shrink=1.0)
    assert vd.decide([g], 0.03, [], [], gap_cells=none, null_cells=none).effect == 'pot_offset'
