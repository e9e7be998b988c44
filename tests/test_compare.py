"""`ntv compare` (seed 000 section VI) on a nominal bag and on the shipped test set."""
import json
from pathlib import Path
import subprocess

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
# Group delay at low frequency of the 2nd-order 3 Hz Butterworth: sqrt(2) / (2 pi fc)
TAU_S = np.sqrt(2) / (2 * np.pi * 3.0)


def _nominal(ws_env, tmp_path, speed, tilt):
    bag = tmp_path / f'nominal_{speed}_{tilt}'
    subprocess.run(['ntv', 'sim', '--speed', str(speed), '--tilt', tilt, '--noise', 'off',
                    '--duration', '10', '--out', str(bag)], env=ws_env, check=True,
                   capture_output=True, timeout=300)
    return bag


def test_nominal_bag_error_is_the_filter_delay(ws_env, tmp_path):
    # With the model that made the bag, the only gap is the 3 Hz filter: a delay tau of
    # the inputs, so the roll error is tau x roll rate (10 % for the filter's amplitude
    # roll-off above the delay); filtering forward and backward removes the delay and
    # leaves less than a fifth of it.
    from ntv_gap import compare
    from ntv_ingest.recording import read_recording
    bag = _nominal(ws_env, tmp_path, 8.0, 'driver')
    rec = read_recording(bag)
    rate = np.gradient(rec.truth['body_roll'], 0.01, axis=0)
    delay_error = TAU_S * np.sqrt(np.mean(rate ** 2, axis=0))
    causal = compare.compare(rec)
    rms = np.sqrt(np.mean(causal.error ** 2, axis=0))
    assert np.all(rms <= 1.1 * delay_error), (rms, delay_error)
    zero = compare.compare(rec, zero_phase=True)
    rms0 = np.sqrt(np.mean(zero.error ** 2, axis=0))
    assert np.all(rms0 <= 0.2 * delay_error), (rms0, delay_error)


@pytest.mark.parametrize('speed', ['4.7', '8.0'])
@pytest.mark.parametrize('tilt', ['none', 'driver'])
def test_test_set_shows_the_gap(ws_env, tmp_path, speed, tilt):
    # The reference vehicle (road roughness + strut friction + sensors) leaves a gap
    # beyond the filter's: its roll error exceeds that of a nominal noise-free bag.
    out = tmp_path / 'c.json'
    subprocess.run(['ntv', 'compare', str(REPO / 'bags' / 'slalom' / f'{speed}_{tilt}'),
                    '--json', str(out)], env=ws_env, check=True, capture_output=True,
                   timeout=300)
    real = json.loads(out.read_text())
    subprocess.run(['ntv', 'compare', str(_nominal(ws_env, tmp_path, float(speed), tilt)),
                    '--json', str(out)], env=ws_env, check=True, capture_output=True,
                   timeout=300)
    nominal = json.loads(out.read_text())
    for body in ('m_b1', 'm_b2'):
        assert real['rms_roll_rad'][body] > nominal['rms_roll_rad'][body], (body, real, nominal)
    assert set(real) >= {'rms_roll_rad', 'max_abs_roll_error_rad'}
