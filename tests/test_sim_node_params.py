"""sim_node reads its parameters from the YAML file; bad parameters are refused in one line."""
from pathlib import Path
import subprocess

REPO = Path(__file__).resolve().parents[1]
SIM_NODE = REPO / 'ros_ws' / 'install' / 'ntv_sim' / 'lib' / 'ntv_sim' / 'sim_node'
PARAMS = REPO / 'ros_ws' / 'install' / 'ntv_sim' / 'share' / 'ntv_sim' / 'config' / 'sim_node.yaml'


def test_params_file_is_installed_and_runs(ws_env):
    assert PARAMS.is_file()
    p = subprocess.run([str(SIM_NODE), '--ros-args', '--params-file', str(PARAMS),
                        '-p', 'duration_s:=0.5', '-p', 'real_time_factor:=5.0',
                        '-p', 'exit_at_end:=true'],
                       env=ws_env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]


def test_bad_scenario_is_one_line_and_non_zero(ws_env):
    p = subprocess.run([str(SIM_NODE), '--ros-args', '-p', 'scenario:=moose'],
                       env=ws_env, capture_output=True, text=True, timeout=120)
    assert p.returncode != 0
    errors = [line for line in p.stderr.splitlines() if 'error' in line]
    assert len(errors) == 1 and 'scenario' in errors[0], p.stderr
