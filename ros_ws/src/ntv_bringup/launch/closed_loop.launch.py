"""The closed tilt loop: sim_node + estimator_node + tilt_controller_node.

    ros2 launch ntv_bringup closed_loop.launch.py namespace:=car1 speed_mps:=6.0

Arguments: namespace, vehicle_file, speed_mps (-1: the model's), tilt (controller,
driver, none), law (steering, zero_torque, off), use_sim_time. The processes and their
parameters come from ntv_bringup.plans.closed_loop (the same plan the tests start
without launch).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, GroupAction, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node, PushROSNamespace, SetParameter
from ntv_bringup import plans

ARGS = {'namespace': ('', 'namespace of the vehicle (car1: /car1/ntv/...)'),
        'vehicle_file': ('', "vehicle file (YAML); '': the paper's IPM tables"),
        'speed_mps': ('-1.0', "forward speed, m/s (-1: the model's default)"),
        'tilt': ('controller', 'tilt at J_r,d: controller, driver, none'),
        'law': ('steering', 'controller law: steering, zero_torque, off'),
        'use_sim_time': ('false', 'every node on /clock (sim_node publishes it)')}


def _actions(context):
    v = {k: LaunchConfiguration(k).perform(context) for k in ARGS}
    plan = plans.closed_loop(v['namespace'], v['vehicle_file'], float(v['speed_mps']),
                             v['tilt'], v['law'], v['use_sim_time'].lower() == 'true')
    return [GroupAction(_group(plan))]


def _group(plan):
    config = os.path.join(get_package_share_directory('ntv_bringup'), 'config')
    actions = [PushROSNamespace(plan.namespace)] if plan.namespace else []
    actions += [SetParameter(name=k, value=v) for k, v in plan.shared.items()]
    actions += [Node(package=p.package, executable=p.executable, output='screen',
                     arguments=list(p.arguments),
                     parameters=[os.path.join(config, f) for f in p.param_files]
                     + [p.parameters], remappings=list(p.remaps))
                for p in plan.processes]
    return actions


def generate_launch_description():
    return LaunchDescription(
        [DeclareLaunchArgument(k, default_value=d, description=t)
         for k, (d, t) in ARGS.items()] + [OpaqueFunction(function=_actions)])
