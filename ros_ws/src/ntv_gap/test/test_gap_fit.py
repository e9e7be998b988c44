"""A candidate fitted on noisy runs recovers the effect that made them (simulation)."""
import yaml

from ntv_gap import blind
from ntv_gap import diagnose as dg
from ntv_sim import replay
from ntv_sim.run import RunRequest, simulate_run

LEAN_M = 0.08


def test_driver_lean_is_not_attenuated_by_the_input_noise(tmp_path):
    # The replay is driven by the noisy potentiometer. Had the lean's sensitivity been
    # simulated on that input, it would hold the lean's response to the pot noise, which
    # the measurement does not have, and least squares would shrink the estimate towards
    # zero (errors in variables: 33-45 % low before the sensitivities were taken on the
    # denoised replay). The estimate's sd on this layout is ~6 mm: 20 % is ~2.7 sd.
    effects = tmp_path / 'lean.yaml'
    effects.write_text(f'effects: [{{name: driver_lean, params: {{offset_m: {LEAN_M}}}}}]\n')
    runs = []
    for k, (v, tilt) in enumerate(blind.FIT_LAYOUT + blind.HOLD_LAYOUT):
        res = simulate_run(RunRequest(speed_mps=v, tilt=tilt, duration_s=blind.DURATION_S,
                                      seed=40 + k, noise=True, effects_path=str(effects)))
        runs.append(replay.from_streams(f'{k}_{tilt}_{v:g}', res.streams))
    d = dg.diagnose(runs[:3], runs[3:], effects=['driver_lean'], baseline=False)
    fit = d.fits[0]
    est = fit.params['offset_m']
    lo, hi = fit.ci90['offset_m']
    assert abs(est - LEAN_M) < 0.2 * LEAN_M, est
    assert lo <= LEAN_M <= hi, (lo, hi)


def test_two_effects_at_once_are_both_named_with_their_parameters(tmp_path):
    # A driver lean and an IMU delay together: the verdict names the larger first, the
    # other is added on top of it, and the joint re-fit gives each its own value (a
    # greedy freeze would leave the first's estimate with what it took of the second).
    delay = 0.02
    effects = tmp_path / 'two.yaml'
    effects.write_text(yaml.safe_dump({'effects': [
        {'name': 'driver_lean', 'params': {'offset_m': LEAN_M}},
        {'name': 'sensor_delay', 'params': {'imu_delay_s': delay}}]}))
    runs = []
    for k, (v, tilt) in enumerate(blind.FIT_LAYOUT + blind.HOLD_LAYOUT):
        res = simulate_run(RunRequest(speed_mps=v, tilt=tilt, duration_s=blind.DURATION_S,
                                      seed=60 + k, noise=True, effects_path=str(effects)))
        runs.append(replay.from_streams(f'{k}_{tilt}_{v:g}', res.streams))
    d = dg.diagnose(runs[:3], runs[3:], effects=['driver_lean', 'sensor_delay', 'mass_error'],
                    baseline=False)
    named = {e['effect']: e for e in d.verdict.effects}
    assert set(named) == {'driver_lean', 'sensor_delay'}, d.verdict.reason
    assert d.verdict.effect == d.verdict.effects[0]['effect']
    for effect, name, truth in (('driver_lean', 'offset_m', LEAN_M),
                                ('sensor_delay', 'imu_delay_s', delay)):
        lo, hi = named[effect]['ci90'][name]
        assert lo <= truth <= hi, (effect, named[effect])
    assert all(e['added_holdout_shrink'] > 0 for e in d.verdict.effects)
    assert len(d.cells_after) == 2
