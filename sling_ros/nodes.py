"""The node list and each node's own parameters: one source of truth for
setup.py (executables), the launch file, `sling run` and msg_docs.

No rclpy here: setup.py imports this module.
"""
from __future__ import annotations

from dataclasses import dataclass

from .core.schema import Param

SIM_PARAMS = (
    Param("mode", "", "lockstep: advance one control period per answered command; "
          "realtime: paced by the wall clock, commands held as they arrive",
          default="lockstep", kind=str, choices=("lockstep", "realtime")),
    Param("real_time_factor", "", "sim seconds per wall second in realtime mode",
          default=1.0, low=0.0, high=1e6),
)
SUPERVISOR_PARAMS = (
    Param("tension_warn", "N", "filtered tension at which diagnostics turn WARN",
          default=float("inf"), low=0.0),
    Param("tension_trip", "N", "filtered tension that trips the latched protection",
          default=float("inf"), low=0.0),
    Param("tension_filter_time", "s", "time constant of the tension low-pass filter (sim time)",
          default=0.0, low=0.0, low_open=False),
    Param("trip_action", "", "what a trip does until reset: hold (winch and hub stopped) or "
          "abort (mission ended)", default="hold", kind=str, choices=("hold", "abort")),
    Param("stale_timeout", "s", "wall time without state after which diagnostics are STALE",
          default=2.0, low=0.0),
    Param("phase_grace", "s", "sim time the controller's phase may differ from the measured one "
          "before a WARN", default=0.0, low=0.0, low_open=False),
)

RECORDER_PARAMS = (
    Param("bag_path", "", "directory of the rosbag2 bag to write (must not exist); empty: "
          "runs/<UTC time>-recording", default="", kind=str),
    Param("storage", "", "rosbag2 storage plugin", default="mcap", kind=str,
          choices=("mcap", "sqlite3")),
    Param("extra_topics", "", "comma-separated topics to record besides the contract's "
          "(types found on the graph)", default="", kind=str),
    Param("segment_period", "s", "wall time between closed bag files: a killed recorder "
          "loses at most this much, plus the ~0.1 s a file takes to close",
          default=1.0, low=0.0, high=3600.0),
)


@dataclass(frozen=True)
class NodeSpec:
    executable: str  # console script, installed to lib/sling_ros for `ros2 run`
    entry: str  # module:function
    name: str  # default node name
    params: tuple[Param, ...]  # node-specific parameters (besides the mission schema)
    summary: str


NODES = (
    NodeSpec("sling_sim_node", "sling_sim_node.node:main", "sling_sim", SIM_PARAMS,
             "the plant: publishes /clock and the sling state, integrates the commands"),
    NodeSpec("sling_control_node", "sling_control_node.node:main", "sling_control", (),
             "the scheduled scenario's open-loop laws: state in, commands out"),
    NodeSpec("sling_supervisor_node", "sling_ros.supervisor_node:main", "sling_supervisor",
             SUPERVISOR_PARAMS, "mission phases and tension limits from the measured state"),
    NodeSpec("sling_recorder_node", "sling_ros.recorder_node:main", "sling_recorder",
             RECORDER_PARAMS, "every topic of the contract into a rosbag2 bag (MCAP)"),
)
SIM, CONTROLLER, SUPERVISOR, RECORDER = NODES
PACKAGE = "sling_ros"  # the ament package: executables in lib/sling_ros
