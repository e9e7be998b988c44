"""Ground forces estimated on a replayed bag, on the bag's time.

    ros2 launch ntv_bringup replay_estimation.launch.py bag:=results/demo/slalom loop:=true

``ntv replay BAG --clock`` publishes the bag with /clock; estimator_node runs with
use_sim_time (config/replay_estimation.yaml, /**). Arguments: bag, namespace,
vehicle_file, rate, loop. The plan: ntv_bringup.plans.replay_estimation.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, GroupAction, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node, PushROSNamespace, SetParameter
from ntv_bringup import plans

ARGS = {'bag': (None, 'the bag directory to replay'),
        'namespace': ('', 'namespace of the estimator (the bag keeps its topic names)'),
        'vehicle_file': ('', "vehicle file (YAML); '': the paper's IPM tables"),
        'rate': ('1.0', 'replay rate'),
        'loop': ('false', 'replay in a loop (time jumps back at each loop)')}


def _actions(context):
    v = {k: LaunchConfiguration(k).perform(context) for k in ARGS}
    plan = plans.replay_estimation(v['bag'], v['namespace'], v['vehicle_file'],
                                   float(v['rate']), v['loop'].lower() == 'true')
    config = os.path.join(get_package_share_directory('ntv_bringup'), 'config')
    actions = [PushROSNamespace(plan.namespace)] if plan.namespace else []
    actions += [SetParameter(name=k, value=val) for k, val in plan.shared.items()]
    for p in plan.processes:
        if not p.package:
            actions.append(ExecuteProcess(cmd=[p.executable, *p.arguments], output='screen'))
            continue
        actions.append(Node(package=p.package, executable=p.executable, output='screen',
                            parameters=[os.path.join(config, f) for f in p.param_files]
                            + [p.parameters], remappings=list(p.remaps)))
    return [GroupAction(actions)]


def generate_launch_description():
    return LaunchDescription(
        [DeclareLaunchArgument(k, description=t, **({} if d is None else
                                                     {'default_value': d}))
         for k, (d, t) in ARGS.items()] + [OpaqueFunction(function=_actions)])
