"""Seed 000 Appendix A: thresholds, the ordering (A11) over tilt angles, the CLI JSON."""
import json
import math

import numpy as np
import pytest

from ntv_control import rollover


@pytest.fixture(scope='module')
def geo():
    return rollover.geometry_from_model()


@pytest.mark.parametrize('theta', np.linspace(0.01, 1.5, 40))
def test_a11_ordering(geo, theta):
    out = rollover.thresholds(theta, geo)
    assert out['whole_car_tilt'] > out['half_car_tilt'] > out['nontilting'] > 0


def test_zero_tilt_all_equal_and_symmetry(geo):
    out = rollover.thresholds(0.0, geo)
    assert out['whole_car_tilt'] == pytest.approx(out['nontilting'])
    assert out['half_car_tilt'] == pytest.approx(out['nontilting'])
    assert rollover.thresholds(-0.2, geo) == rollover.thresholds(0.2, geo)


def test_a10_by_hand(geo):
    # nontilting: a_l/g = t / (height of the whole mass centre above the ground)
    y_m = geo.e * (geo.h_w - geo.h_cw + geo.h_b) + geo.f * (geo.h_w - geo.h_cw + geo.h_c)
    assert rollover.nontilting(geo) == pytest.approx(geo.t / y_m)
    assert 0.4 < y_m < 0.7 and geo.t == pytest.approx(0.475)


def test_bad_theta():
    with pytest.raises(ValueError):
        rollover.thresholds(math.pi / 2)


def test_cli_json(tmp_path):
    from ntv_tools.cli import main
    path = tmp_path / 'r.json'
    assert main(['rollover', '--model', 'ipm', '--json', str(path)]) == 0
    out = json.loads(path.read_text())
    assert out['theta_d_rad'] == pytest.approx(0.35)          # the tilt limiter's angle
    assert out['whole_car_tilt'] > out['half_car_tilt'] > out['nontilting']
    assert main(['rollover', '--theta-d', '0.1', '--json', str(path)]) == 0
    assert json.loads(path.read_text())['theta_d_rad'] == 0.1
    assert main(['rollover', '--theta-d', 'nan']) == 2
