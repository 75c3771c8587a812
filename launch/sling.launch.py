"""The sling graph that `sling run` starts, for `ros2 launch` on a full ROS 2 install.

    ros2 launch sling_ros sling.launch.py mission:=/path/to/mission.params.yaml mode:=lockstep
    ros2 launch sling_ros sling.launch.py mission:=... sim:=false   # motor drivers are the plant

Every node of `sling_ros.nodes.NODES` is started (executable, node name and the
node-specific parameters come from there), each with the ROS params file given
as `mission` (default: share/sling_ros/config/ros/paper_fig4.params.yaml of the
installed package). `mode` (lockstep|realtime) goes to the node that declares a
`mode` parameter: the simulator; `sim:=false` leaves the simulator out, for motor
drivers serving its topics (the recorder then stamps on the wall clock). The
nodes then wait; start the mission with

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
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from sling_ros.nodes import NODES, PACKAGE, PLANT, RECORDING

DEFAULT_MISSION = ("config", "ros", "paper_fig4.params.yaml")


def generate_launch_description():
    share = get_package_share_directory(PACKAGE)
    mode_param = next(s.param("mode") for s in NODES if s.param("mode") is not None)
    mission = LaunchConfiguration("mission")
    mode = LaunchConfiguration("mode")
    actions = [
        DeclareLaunchArgument(
            "mission", default_value=os.path.join(share, *DEFAULT_MISSION),
            description="ROS params file with the mission parameters of every node"),
        DeclareLaunchArgument(
            "mode", default_value=mode_param.default, choices=list(mode_param.choices),
            description=f"simulator mode: {mode_param.description}"),
        DeclareLaunchArgument(
            "sim", default_value="true", choices=["true", "false"],
            description="start the simulator; false: motor drivers on this domain are the plant"),
    ]
    sim = LaunchConfiguration("sim")
    for spec in NODES:
        parameters = [mission]
        if spec.param("mode") is not None:
            parameters.append({"mode": mode})
        if spec.role == RECORDING:  # receive times on sim time only when the simulator runs
            parameters.append({"use_sim_time": sim})
        condition = IfCondition(sim) if spec.role == PLANT else None
        actions.append(Node(package=PACKAGE, executable=spec.executable, name=spec.name,
                            parameters=parameters, output="screen", condition=condition))
    return LaunchDescription(actions)
