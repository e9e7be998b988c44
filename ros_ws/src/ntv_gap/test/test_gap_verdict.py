"""Verdict logic of ntv gap on constructed fits (no simulation)."""
from dataclasses import replace

import numpy as np
import pytest

from ntv_gap import verdict as vd
from ntv_gap.candidates import Chi2Change, Fit, excess_shrink


def make_fit(effect, delta, dnorm, shrink_after_frac=0.1, homo=0.5, bins=1000,
             before=2000.0, pred=None):
    # the same chi^2 before and after on the fit and the held-out runs
    chi2 = Chi2Change(before, bins * (1 + (before / bins - 1) * shrink_after_frac ** 2), bins)
    return Fit(effect=effect, params={'p': 1.0}, ci90={'p': [0.5, 1.5]}, stochastic=False,
               k=1, fit_chi2=chi2, hold_chi2=chi2, delta_hold=delta,
               z_hold=delta / (2 * dnorm), hold_d_norm=dnorm, homogeneity_p=homo,
               heterogeneity=float('inf'), screened_out=False, sims=2, rms_by_signal={},
               fit_pred=[], hold_pred=[pred if pred is not None else np.zeros((4, 10))])


class _Blk:
    def whiten(self, x):
        return x


def test_excess_shrink():
    assert excess_shrink(2000, 1000, 1000) == pytest.approx(1.0)
    assert excess_shrink(2000, 2000, 1000) == pytest.approx(0.0)
    assert excess_shrink(5000, 2000, 1000) == pytest.approx(0.5)


def test_none_when_within_floor():
    f = make_fit('accel_bias', delta=2.0, dnorm=1.0)
    v = vd.decide([f], 0.01, [], [])
    assert v.effect == 'none' and v.set == []


def test_unexplained_when_gap_but_no_candidate():
    f = make_fit('accel_bias', delta=-5.0, dnorm=3.0)
    v = vd.decide([f], 0.8, [], [])
    assert v.effect == 'unexplained'


def test_unexplained_when_best_explains_little():
    f = make_fit('driver_lean', delta=500.0, dnorm=10.0, shrink_after_frac=0.8)
    v = vd.decide([f], 1.0, [], [])
    assert v.effect == 'unexplained' and v.partial == 'driver_lean'


def test_unexplained_when_parameter_differs_between_runs():
    # a different parameter on every run (material: heterogeneity defaults to inf) and a
    # held-out shrink of 0.6 < SHRINK_TRANSFER
    f = make_fit('driver_lean', delta=500.0, dnorm=10.0, homo=1e-9, shrink_after_frac=0.4)
    assert vd.decide([f], 1.0, [], []).effect == 'unexplained'


def test_single_effect():
    rng = np.random.default_rng(0)
    a = make_fit('road_bank', 900.0, 15.0, pred=rng.normal(0, 5, (4, 10)))
    b = make_fit('accel_bias', 100.0, 15.0, shrink_after_frac=0.9,
                 pred=rng.normal(0, 5, (4, 10)))
    v = vd.decide([b, a], 1.0, [], [_Blk()])
    assert v.effect == 'road_bank' and v.set == []


def test_set_when_indistinguishable():
    p = np.ones((4, 10))
    a = make_fit('accel_bias', 900.0, 15.0, pred=p)
    b = make_fit('imu_misalignment', 899.0, 15.0, pred=p * 1.001)
    v = vd.decide([a, b], 1.0, [], [_Blk()])
    assert v.effect == 'accel_bias'
    assert set(v.set) == {'accel_bias', 'imu_misalignment'}
    assert v.separating_run and v.separating_run[0]['pair'] == ['accel_bias', 'imu_misalignment']


def test_localised_gap_without_candidate_is_unexplained():
    # the average is within the floor, but a band x phase cell is beyond it (Holm)
    f = make_fit('accel_bias', delta=-5.0, dnorm=3.0)
    cells = {'beyond': 2, 'alpha_familywise': 1e-3, 'gap': True}
    assert vd.decide([f], 0.01, [], [], gap_cells=cells).effect == 'unexplained'
    assert vd.decide([f], 0.01, [], [], gap_cells={'beyond': 0, 'alpha_familywise': 1e-3,
                                                   'gap': False}).effect == 'none'


class _Member:
    def __init__(self, fit):
        self.fit, self.set, self.added_shrink = fit, [], fit.hold_chi2.shrink


def test_effects_that_each_explain_a_part_are_named_together():
    # each removes 0.2 of the gap alone (< SHRINK_MIN) at z = 25: unexplained alone; the
    # joint model is named when together they remove SHRINK_MIN, else it stays unexplained
    a = make_fit('mass_error', 500.0, 10.0, shrink_after_frac=0.8)
    b = make_fit('tire_lateral_compliance', 400.0, 10.0, shrink_after_frac=0.8)
    assert a.hold_chi2.shrink < vd.SHRINK_MIN
    v = vd.decide([a, b], 1.0, [], [])
    assert (v.effect, v.partial) == ('unexplained', 'mass_error')
    assert vd.joint_start(v, [a, b]) is a
    named = vd.with_members(v, [_Member(a), _Member(b)], ['b added'], 0.4)
    assert named.effect == 'mass_error' and named.partial is None
    assert [e['effect'] for e in named.effects] == ['mass_error', 'tire_lateral_compliance']
    short = vd.with_members(v, [_Member(a), _Member(b)], ['b added'], 0.2)
    assert (short.effect, short.effects) == ('unexplained', [])
    assert vd.with_members(v, [_Member(a)], [], 0.2).effect == 'unexplained'


def test_no_joint_model_from_a_candidate_that_explains_nothing_alone():
    # below z = Z_EFFECT, a random one, or one with a different parameter on every run
    weak = make_fit('mass_error', 40.0, 10.0, shrink_after_frac=0.8)
    het = make_fit('driver_lean', 500.0, 10.0, shrink_after_frac=0.8, homo=1e-9)
    rnd = replace(make_fit('road_roughness', 500.0, 10.0, shrink_after_frac=0.8),
                  stochastic=True)
    for f in (weak, het, rnd):
        v = vd.Verdict('unexplained', [], 0.9, 'gap', partial=f.effect)
        assert vd.joint_start(v, [f]) is None
    assert vd.joint_start(vd.Verdict('none', [], 0.9, 'floor'), [weak]) is None


def _runs(rng, scale1, extra1):
    # four runs, two parameters; run 1 holds scale1^2 of the others' information on the
    # second and its residual has extra1 x its own column in it
    jac = [[], []]
    resid = []
    for b in range(4):
        c0 = rng.normal(size=(2000, 3)) + 0j
        c1 = rng.normal(size=(2000, 3)) * (scale1 if b == 1 else 1.0) + 0j
        e = rng.normal(size=(2000, 3)) * np.sqrt(0.5) * (1 + 1j)
        if b == 1:
            e = e + extra1 * c1
        jac[0].append(c0)
        jac[1].append(c1)
        resid.append(e)
    return [jac[0][:3], jac[1][:3]], [jac[0][3:], jac[1][3:]], resid[:3], resid[3:]


def test_a_run_that_cannot_identify_a_parameter_does_not_make_it_heterogeneous():
    from ntv_gap.candidates import Fitter
    rng = np.random.default_rng(3)
    x = np.zeros(2)
    # run 1 holds 1e-4 of the second parameter's information (a pot gain on a no-tilt
    # run): its own value of it, 20 +- 0.7, fits what the column holds there, not the
    # effect; it removes ~240 chi^2 (of a pooled gain of 1000)
    jf, jh, ef, eh = _runs(rng, 0.01, 20.0)
    p, h, _ = Fitter._homogeneity(None, x, jf, jh, ef, eh, 1000.0)
    assert p > 1e-3 and h < 0.02
    # the same disagreement where the run identifies the parameter: heterogeneous
    jf, jh, ef, eh = _runs(rng, 1.0, 0.35)
    p, h, _ = Fitter._homogeneity(None, x, jf, jh, ef, eh, 1000.0)
    assert p < 1e-10 and h > vd.HETEROGENEITY
