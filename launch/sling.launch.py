"""The sling graph that `sling run` starts, for `ros2 launch` on a full ROS 2 install.

    ros2 launch sling_ros sling.launch.py mission:=/path/to/mission.params.yaml mode:=lockstep
    ros2 launch sling_ros sling.launch.py mission:=... mode:=drivers   # motor drivers are the plant

The nodes of `sling_ros.nodes.NODES` that run in `mode` are started (executable,
node name, the modes it runs in and its own parameters come from there), each
with the ROS params file given as `mission` (default:
share/sling_ros/config/ros/paper_fig4.params.yaml of the installed package).
`mode` also goes to the nodes that declare a `mode` parameter (the simulator);
in a mode without the simulator the recorder stamps on the wall clock. The nodes
then wait; start the mission with

    ros2 service call /sling/start std_srvs/srv/Trigger

(hold/resume/abort/reset: the same call on /sling/hold, /sling/resume, ...).
A params file holds the mission in a `/**:` block for every node and each node's
own parameters under its name, as `sling run` and `sling params` write it.

The launch imports stay in this file: the package never imports it.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

from sling_ros.core.vocabulary import LOCKSTEP, LOOP_MODES
from sling_ros.nodes import LAUNCHED, PACKAGE, RECORDING, SIM

DEFAULT_MISSION = ("config", "ros", "paper_fig4.params.yaml")


def _mode_in(mode, modes):
    """True when the launch argument `mode` is one of `modes`."""
    return PythonExpression(["'", mode, f"' in {list(modes)!r}"])


def generate_launch_description():
    share = get_package_share_directory(PACKAGE)
    mission = LaunchConfiguration("mission")
    mode = LaunchConfiguration("mode")
    actions = [
        DeclareLaunchArgument(
            "mission", default_value=os.path.join(share, *DEFAULT_MISSION),
            description="ROS params file with the mission parameters of every node"),
        DeclareLaunchArgument(
            "mode", default_value=LOCKSTEP, choices=list(LOOP_MODES),
            description="lockstep or realtime: the simulator is the plant; drivers: motor "
                        "drivers already on this domain are"),
    ]
    for spec in LAUNCHED:
        parameters = [mission]
        if spec.param("mode") is not None:
            parameters.append({"mode": mode})
        if spec.role == RECORDING:  # receive times on sim time only when the simulator runs
            parameters.append({"use_sim_time": _mode_in(mode, SIM.modes)})
        condition = None if set(LOOP_MODES) <= set(spec.modes) else IfCondition(
            _mode_in(mode, spec.modes))
        actions.append(Node(package=PACKAGE, executable=spec.executable, name=spec.name,
                            parameters=parameters, output="screen", condition=condition))
    return LaunchDescription(actions)
