"""The node list: one source of truth for setup.py (packages and executables), the
launch file, `sling run`, the interface contract's tests and msg_docs.

Every node is a top-level package of its executable's name with a `node.main`;
adding one means a `NodeSpec` here (appended to `NODES`) and its package.
No rclpy here: setup.py imports this module.
"""
from __future__ import annotations

from dataclasses import dataclass

from .core.schema import Param
from .core.vocabulary import HIL, LOCKSTEP, LOOP_MODES, MODE_HOLD, RUN_MODES, SIM_MODES, TRIP_ACTIONS

PACKAGE = "sling_ros"  # the ament package: executables in lib/sling_ros

# What a node is to the graph (the recorder is left out by `sling run --no-record`).
PLANT, CONTROL, SUPERVISION, RECORDING = "plant", "control", "supervision", "recording"


@dataclass(frozen=True)
class NodeSpec:
    executable: str  # console script and package name, installed to lib/sling_ros for `ros2 run`
    name: str  # default node name
    role: str  # PLANT, CONTROL, SUPERVISION or RECORDING
    modes: tuple[str, ...]  # the run modes (vocabulary.RUN_MODES) it is started in
    params: tuple[Param, ...]  # node-specific parameters (besides the mission schema)
    summary: str

    @property
    def entry(self) -> str:
        """The console script's entry point, module:function."""
        return f"{self.executable}.node:main"

    def param(self, name: str) -> Param | None:
        """The node-specific parameter called `name`, or None."""
        return next((p for p in self.params if p.name == name), None)


# Parameters more than one node declares; `sling run` gives each node those it declares.
REAL_TIME_FACTOR = Param("real_time_factor", "", "realtime mode: sim seconds per wall second",
                         default=1.0, low=0.0, high=1e6)
COMMAND_TIMEOUT = Param(
    "command_timeout", "s", "wall time a state may go unanswered: the simulator (in realtime) "
    "then holds the sling itself, the supervisor trips on a silent controller; null: 3 control "
    "periods (control_period / real_time_factor of wall time each; the supervisor in lockstep: "
    "stale_timeout)", default=None, low=0.0, high_open=True, nullable=True)


# The nodes on the loop's path (plant, controller, supervisor) keep wall time ahead of
# other load on the host only under a realtime scheduler (measured, two busy loops on
# two cores: 4-6 % of the ODrive rig's states answered late under the default one, none
# under SCHED_FIFO). A real-time kernel is not needed for that.
REALTIME_PRIORITY = Param(
    "realtime_priority", "", "SCHED_FIFO priority of the node's threads when it keeps wall "
    "time (every mode but lockstep); 0: the default scheduler. Refused (no CAP_SYS_NICE, "
    "no RLIMIT_RTPRIO): a warning, and the default scheduler", default=50, kind=int, low=0,
    low_open=False, high=99)


def command_timeout(value: float | None, wall_period: float) -> float:
    """COMMAND_TIMEOUT as it acts: `value`, or (null) 3 control periods of wall time."""
    return value or 3.0 * wall_period


# A measured state's resolution (core.phases.Resolution): `sling run --mode hil` sets both
# from the rig file (one count of the winch encoder, one of the hub's velocity).
LENGTH_RESOLUTION = Param("length_resolution", "m", "resolution of the measured tether "
                          "length: deployment ends within it of final_length", default=0.0,
                          low=0.0, low_open=False, high=1.0)
RATE_RESOLUTION = Param("rate_resolution", "rad/s", "resolution of the measured hub rate: a "
                        "spin ends within it of its target rate", default=0.0, low=0.0,
                        low_open=False, high=1.0)
RESOLUTION = (LENGTH_RESOLUTION, RATE_RESOLUTION)

RUN_MODE = Param("mode", "", "how the plant runs: lockstep waits for each command (every "
                 "sample read); realtime and drivers keep wall time (the latest sample "
                 "answered, commands have deadlines)", default=LOCKSTEP, kind=str,
                 choices=LOOP_MODES)


def _derived(name: str, unit: str, what: str, rule: str, runtime: bool = False) -> Param:
    """A limit of the safety envelope: null derives it from the offline prediction."""
    return Param(name, unit, f"{what}; null: {rule} (core.safety)", default=None, low=0.0,
                 nullable=True, runtime=runtime)


SIM = NodeSpec(
    "sling_sim_node", "sling_sim", PLANT, SIM_MODES,  # drivers mode: motor drivers are the plant
    (Param("mode", "", "lockstep: advance one control period per answered command; "
           "realtime: paced by the wall clock, commands held as they arrive",
           default=LOCKSTEP, kind=str, choices=SIM_MODES),
     REAL_TIME_FACTOR, COMMAND_TIMEOUT, REALTIME_PRIORITY),
    "the plant: publishes /clock and the sling state, integrates the commands")

# The supervisor repeats its mode this often (s wall). A controller that saw a gap in
# the states holds until the next one (it cannot know whether a trip came meanwhile),
# so this bounds that hold (at 2 Hz, a 0.5 s hold mid-deployment pushed the tabletop
# tether beyond its angle limit).
MODE_REPEAT = 0.05
SUPERVISOR_TIMEOUT = Param(
    "supervisor_timeout", "s", f"wall time without a mode message from the supervisor (it "
    f"repeats its mode every {MODE_REPEAT:g} s) after which the controller holds the sling "
    "until the next one: a supervisor stopped, starved or cut off cannot trip it any more "
    "(every mode but lockstep)", default=10 * MODE_REPEAT, low=0.0)

CONTROLLER = NodeSpec(
    "sling_control_node", "sling_control", CONTROL, RUN_MODES,
    (RUN_MODE, REAL_TIME_FACTOR, COMMAND_TIMEOUT, SUPERVISOR_TIMEOUT, REALTIME_PRIORITY,
     *RESOLUTION),
    "the scheduled scenario's open-loop laws: state in, commands out")

SUPERVISOR = NodeSpec(
    "sling_supervisor_node", "sling_supervisor", SUPERVISION, RUN_MODES,
    (RUN_MODE, REAL_TIME_FACTOR, COMMAND_TIMEOUT, REALTIME_PRIORITY, *RESOLUTION,
     Param("command_deadline", "s", "wall time after its state by which a command counts as "
           "on time; null: one control period (control_period / real_time_factor), none in "
           "lockstep", default=None, low=0.0, high_open=True, nullable=True),
     Param("max_deadline_miss_fraction", "", "states answered late or never beyond which a "
           "completed mission is degraded", default=0.01, low=0.0, low_open=False, high=1.0),
     _derived("tension_warn", "N", "filtered tension at which diagnostics turn WARN",
              "1.1 x the predicted peak tension", runtime=True),
     _derived("tension_trip", "N", "filtered tension that trips the latched protection",
              "1.25 x the predicted peak tension", runtime=True),
     Param("tension_filter_time", "s", "time constant of the tension low-pass filter (sim time)",
           default=0.0, low=0.0, low_open=False, runtime=True),
     Param("load_cell_noise", "N", "rms noise of one tension sample (the rig's load cell, "
           "measured): slack is judged against it, where the cell can tell slack from taut "
           "(msg_docs/interfaces.md, Safety); 0: a filtered tension below 0 is slack",
           default=0.0, low=0.0, low_open=False),
     _derived("max_hub_rate", "rad/s", "hub rate that trips", "1.1 x the predicted peak"),
     _derived("max_tether_angle", "rad", "tether angle (either way) that trips",
              "1.1 x the predicted peak"),
     _derived("max_tracking_error", "", "difference from the offline prediction that trips, "
              "as a fraction of its peak hub rate and of final_length", "0.1"),
     Param("trip_action", "", "what a trip does until reset: hold (winch stopped, hub rate "
           "held) or abort (the same, and the mission ends)", default=MODE_HOLD, kind=str,
           choices=TRIP_ACTIONS, runtime=True),
     Param("stale_timeout", "s", "wall time without a new state after which the plant counts "
           "as lost (diagnostics STALE, the mission failed)", default=2.0, low=0.0),
     Param("phase_grace", "s", "sim time the controller's phase may differ from the measured "
           "one before a WARN", default=0.0, low=0.0, low_open=False)),
    "mission phases, the safety envelope and the loop's timing from the measured state")

DRIVE = NodeSpec(
    "sling_drive_node", "sling_drive", PLANT, (HIL,),
    (Param("rig", "", "the rig file (config/drives/*.yaml): bus, drives, scaling, timeouts",
           kind=str),
     COMMAND_TIMEOUT, REALTIME_PRIORITY),
    "the motor drivers: a lifecycle node on the rig's drives (CiA-402, ODrive, ros2_control), "
    "emulated or real")

RECORDER = NodeSpec(
    "sling_recorder_node", "sling_recorder", RECORDING, RUN_MODES,
    (Param("bag_path", "", "directory of the rosbag2 bag to write (must not exist); empty: "
           "runs/<UTC time>-recording", default="", kind=str),
     Param("extra_topics", "", "comma-separated topics to record besides the contract's "
           "(types found on the graph)", default="", kind=str),
     Param("max_bag_duration", "s", "a new bag file once a message is this long (on the "
           "recorder's clock) after the file's first; 0: no split by duration",
           default=600.0, low=0.0, low_open=False, high_open=True),
     Param("max_bag_size", "B", "a new bag file once the file has reached this size; 0: no "
           "split by size", default=2**30, kind=int, low=0, low_open=False, high_open=True),
     Param("flush_period", "s", "wall time between flushes of the open file: a killed "
           "recorder loses at most the messages of this last period", default=1.0, low=0.0,
           high=60.0)),
    "every topic of the contract into a rosbag2 bag (MCAP)")

NODES = (SIM, DRIVE, CONTROLLER, SUPERVISOR, RECORDER)
# what the launch file starts: the drive node is brought up by `sling run --mode hil`
LAUNCHED = tuple(spec for spec in NODES if set(spec.modes) & set(LOOP_MODES))
