"""A candidate fitted on noisy runs recovers the effect that made them (simulation)."""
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
