"""Every topic, service and joint name of the interface contract (msg_docs/interfaces.md).

Relative names, so a namespace (`--ros-args -r __ns:=/sling2`) moves a whole sling.
"""

STATE = "sling/joint_states"  # sensor_msgs/JointState, simulator or drivers -> all
COMMAND = "sling/joint_commands"  # sensor_msgs/JointState, controller -> simulator or drivers
CLOCK = "/clock"  # rosgraph_msgs/Clock, simulator
DIAGNOSTICS = "/diagnostics"  # diagnostic_msgs/DiagnosticArray, simulator and supervisor
PHASE = "sling/phase"  # std_msgs/String, controller (latched)
SUPERVISOR_MODE = "sling/supervisor/mode"  # std_msgs/String run|hold|abort, supervisor (latched)
SUMMARY = "sling/mission_summary"  # std_msgs/String (JSON), supervisor (latched)
TELEMETRY = "sling/telemetry"  # sensor_msgs/JointState (a named vector), supervisor

START = "sling/start"  # std_srvs/Trigger, controller
ALREADY_STARTED = "already started"  # its refusal of a second start
SUPERVISOR_UNHEARD = "the supervisor's mode not heard yet"  # START refused: ask again
HOLD = "sling/hold"  # std_srvs/Trigger, supervisor
RESUME = "sling/resume"
ABORT = "sling/abort"
RESET = "sling/reset"

TOPIC_TYPES = {  # the contract's topics and their message types
    STATE: "sensor_msgs/msg/JointState",
    COMMAND: "sensor_msgs/msg/JointState",
    CLOCK: "rosgraph_msgs/msg/Clock",
    DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
    PHASE: "std_msgs/msg/String",
    SUPERVISOR_MODE: "std_msgs/msg/String",
    SUMMARY: "std_msgs/msg/String",
    TELEMETRY: "sensor_msgs/msg/JointState",
}
TOPICS = tuple(TOPIC_TYPES)


# Diagnostics keys that other nodes read (the values are strings, as DiagnosticStatus has them).
SIM_TIME_KEY = "sim_time_s"  # sim time in the simulator's status, mission time in the supervisor's
WATCHDOG_EVENTS_KEY = "watchdog_events"  # the simulator's command watchdog: times it fired
PACING_KEY_PREFIX = "pacing_jitter_"  # the realtime simulator's timer: _p50_ms, _p99_ms, _max_ms
SLACK_KEY = "slack"  # the simulator's first slack tether (core.plant.Slack), which trips


def recorded_count_key(topic: str) -> str:
    """The recorder's diagnostics key for its message count of `topic` (in the root
    namespace)."""
    return f"messages /{topic.lstrip('/')}"


def matched_publishers_key(topic: str) -> str:
    """The recorder's and the supervisor's diagnostics key for the publishers their
    subscription to `topic` has matched (found in the graph is not yet matched)."""
    return f"publishers /{topic.lstrip('/')}"


SERVICES = (START, HOLD, RESUME, ABORT, RESET)


def controller_commands(controller: str) -> str:
    """The command topic of a ros2_control forward command controller
    (std_msgs/Float64MultiArray, one entry per joint)."""
    return f"/{controller}/commands"

HUB = "hub"  # revolute: position theta, velocity theta_dot, effort hub torque
REEL = "tether_reel"  # prismatic: position L, velocity L_dot, effort tether tension
SWING = "tether_swing"  # revolute, unactuated: position phi, velocity phi_dot
STATE_JOINTS = (HUB, REEL, SWING)
COMMAND_JOINTS = (HUB, REEL)  # hub effort = torque; tether_reel velocity = winch rate
