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
A params file holds one `<node name>: {ros__parameters: {...}}` block per node
(or a `/**:` block for all), as `sling run` writes it.

The launch imports stay in this file: the package never imports it.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from sling_ros.nodes import NODES, RECORDER, SIM

PACKAGE = "sling_ros"
DEFAULT_MISSION = ("config", "ros", "paper_fig4.params.yaml")


def _param(spec, name):
    """The node-specific Param called `name` of a NodeSpec, or None."""
    return next((p for p in spec.params if p.name == name), None)


def generate_launch_description():
    share = get_package_share_directory(PACKAGE)
    mode_param = next(_param(s, "mode") for s in NODES if _param(s, "mode") is not None)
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
        if _param(spec, "mode") is not None:
            parameters.append({"mode": mode})
        if spec is RECORDER:  # receive times on sim time only when the simulator runs
            parameters.append({"use_sim_time": sim})
        condition = IfCondition(sim) if spec is SIM else None
        actions.append(Node(package=PACKAGE, executable=spec.executable, name=spec.name,
                            parameters=parameters, output="screen", condition=condition))
    return LaunchDescription(actions)
