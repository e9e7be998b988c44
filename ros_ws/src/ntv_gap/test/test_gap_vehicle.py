"""The diagnosis's observation model is the vehicle file's: IMUs where and as they sit."""
from pathlib import Path

from scipy.spatial.transform import Rotation
import yaml

from ntv_gap import blind
from ntv_gap import diagnose as dg
from ntv_gap.runs import load_run
from ntv_ingest import options
from ntv_sim import replay, vehicle
from ntv_sim.run import RunRequest, simulate_run

MOUNTED = {
    'base': 'ipm',
    'imus': [{'name': 'chassis', 'position_m': [-0.10, 0.05, 0.08],
              'orientation_xyzw': Rotation.from_euler(
                  'xyz', [1.0, -1.5, 2.0], degrees=True).as_quat().tolist()},
             {'name': 'body', 'position_m': [0.30, -0.05, 0.02],
              'orientation_xyzw': Rotation.from_euler(
                  'xyz', [-2.0, 3.0, -4.0], degrees=True).as_quat().tolist()}],
    'sensors': {'potentiometer': {'offset_rad': 0.012, 'gain': 0.97}},
}


def test_a_nominal_vehicle_with_its_mounting_shows_no_gap(tmp_path):
    # Nominal runs (no effect) of a vehicle whose IMUs sit off their reference points and
    # turned, its potentiometer calibrated: diagnosed with its vehicle file, nothing
    # beyond the noise (measured: excess power 0.006 of the floor's); with the paper's
    # file instead, a gap beyond the floor's own power (measured 1.6) that neither a
    # roll of each IMU nor a pot calibration explains (the levers, pitch and yaw of the
    # mounting are in no candidate): 'unexplained'. The excess of a nominal diagnosis
    # scatters by a few hundredths over these ~10^4 bins.
    f = tmp_path / 'vehicle.yaml'
    f.write_text(yaml.safe_dump(MOUNTED))
    v = vehicle.load(f)
    results = []
    for k, (speed, tilt) in enumerate(blind.FIT_LAYOUT + blind.HOLD_LAYOUT):
        res = simulate_run(RunRequest(speed_mps=speed, tilt=tilt, duration_s=blind.DURATION_S,
                                      seed=60 + k, noise=True, vehicle_path=str(f)))
        results.append((f'{k}_{tilt}_{speed:g}', res.streams))
    verdicts = {}
    for label, veh in (('with', v), ('without', vehicle.load())):
        runs = [replay.from_streams(name, s, veh) for name, s in results]
        d = dg.diagnose(runs[:3], runs[3:], effects=['imu_misalignment', 'pot_offset'],
                        baseline=False)
        verdicts[label] = (d.verdict.effect, d.gap_excess)
    assert verdicts['with'][0] == 'none' and verdicts['with'][1] < 0.1, verdicts
    assert verdicts['without'][0] != 'none' and verdicts['without'][1] > 1.0, verdicts


def test_a_run_read_with_the_options_vehicle_file_is_that_vehicles(tmp_path):
    # load_run(path, options) with --vehicle in the options: the run is the file's
    # vehicle, not the paper's (the diagnosis would otherwise compare against the
    # paper's IMU mountings without a word)
    logger = Path(__file__).resolve().parents[4] / 'bags' / 'logger'
    opts = options.make_options(map_file=logger / 'remap.yaml',
                                vehicle=logger / 'vehicle.yaml')
    run, _ = load_run(logger / '8.0_driver', opts)
    assert run.vehicle.key == vehicle.load(logger / 'vehicle.yaml').key
    assert run.vehicle.key != vehicle.load().key
