"""The rig file: how the sling maps onto motor drives (config/drives/*.yaml).

A rig names the bus, the hub motor (torque mode), the winch motor (velocity mode;
its position gives the tether length L), the tether-angle encoder (an encoder
input on one of the drives) and the tension load cell (an analog input on one of
the drives), their node ids, scaling and timeouts, and, for an emulated rig, the
imperfections the emulator gives the drives. `load_rig` checks every key before
anything opens a bus; a bad value raises ConfigError naming the key (dotted, as
`hub.gear_ratio`), the value and the allowed range.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Mapping

from ..core.config import read_yaml_file
from ..core.errors import ConfigError
from ..core.schema import REQUIRED, Param

CIA402, ODRIVE, ROS2_CONTROL = "cia402", "odrive", "ros2_control"
BACKENDS = (CIA402, ODRIVE, ROS2_CONTROL)
CAN_BACKENDS = (CIA402, ODRIVE)
# control periods between a sample and the step from which a command sent after it
# acts: CiA-402 drives latch a target at the next SYNC, ros2_control writes it at the
# controller manager's next update, an ODrive applies a setpoint as it comes
COMMAND_DELAY_CYCLES = {CIA402: 1, ODRIVE: 0, ROS2_CONTROL: 1}
HUB, WINCH = "hub", "winch"  # the two axes, as rig sections and /diagnostics names
AXES = (HUB, WINCH)
TETHER_ANGLE = "tether_angle"  # the rig section of the tether-angle encoder
OWN_NODE = "node"  # a sensor on a CAN node of its own, not on a drive's input
ODRIVE_MAX_NODE_ID = 0x3F  # CANSimple: can id = node id << 5 | command
QUICK_STOP_RAMP, QUICK_STOP_HOLD = "ramp", "hold"  # hub ramps its rate down; winch holds
QUICK_STOPS = (QUICK_STOP_RAMP, QUICK_STOP_HOLD)
LOCAL_INTERFACES = ("virtual", "remote", "socketcan")  # udp_multicast leaves the machine
COUNTS = {"kind": int, "low": 0.0, "high": 2.0**31}
FINITE = {"low": 0.0, "high_open": True, "high": float("inf")}


BUS = (
    Param("interface", "", "python-can interface: socketcan on a real rig, virtual (one "
          "process) or remote (python-can-remote on 127.0.0.1) for the emulator",
          kind=str, choices=("", *LOCAL_INTERFACES), default=""),
    Param("channel", "", "bus channel: can0, or the emulator's virtual channel name, or "
          "ws://127.0.0.1:<port>/", kind=str, default=""),
    Param("bitrate", "bit/s", "CAN bitrate", default=1_000_000, low=0.0, high=1_000_000, kind=int),
    Param("master_node_id", "", "the driver's own node id: its heartbeat's COB-ID 0x700 + id",
          default=127, kind=int, low=0, high=127),
)

TIMING = (
    Param("heartbeat_period", "s", "the driver's heartbeat, which the drives' consumer "
          "(0x1016) watches", default=0.05, low=0.001, high=65.5),
    Param("heartbeat_timeout", "s", "drives: master heartbeat missing this long is a "
          "communication loss (0x6007 action); driver: a drive's heartbeat missing this long "
          "is the drive lost", default=0.3, low=0.001, high=65.5),
    Param("boot_timeout", "s", "wall time for a drive's boot-up or first heartbeat",
          default=5.0, **FINITE),
    Param("sdo_timeout", "s", "wall time for one SDO answer", default=1.0, **FINITE),
    Param("state_timeout", "s", "wall time for one CiA-402 state transition, read back "
          "from the statusword", default=1.0, **FINITE),
    Param("feedback_timeout", "s", "wall time from a cycle's start (CiA-402: its SYNC) for "
          "every drive's feedback; later is a missed cycle (null: one control period, 1.5 "
          "for drives that send on their own clock)", default=None, nullable=True, **FINITE),
    Param("lost_after_missed", "cycles", "missed cycles running after which a drive (or "
          "sensor node) counts as lost and the drives stop", default=3, kind=int, low=1,
          high=1000),
)

AXIS = (
    Param("node_id", "", "the drive's node id on the CAN bus (CANopen, CANSimple)", kind=int,
          low=0, high=127, default=None, nullable=True),
    Param("gear_ratio", "", "motor revolutions per revolution of the hub or drum",
          default=1.0, **FINITE),
    Param("counts_per_rev", "counts", "motor encoder counts per motor revolution (drive "
          "position units)", default=4096, **COUNTS),
    Param("rated_torque", "N m", "the motor's rated torque (0x6076): torque objects are per "
          "mille of it", default=1.0, **FINITE),
    Param("max_torque", "per mille", "torque limit written to 0x6072", default=1000,
          kind=int, low=0, high=32767),
    Param("quick_stop", "", "the drive's quick stop (0x605A): ramp the rate down, or hold "
          "it (winch: brake, rate 0)", kind=str, choices=QUICK_STOPS),
    Param("quick_stop_decel", "rad/s^2", "hub: deceleration of a quick-stop ramp, at the "
          "hub", default=1.0, **FINITE),
    Param("brake_gpio", "", "ODrive winch: the GPIO driving its mechanical brake, engaged "
          "whenever the axis is idle (an ODrive's only reaction to lost communication is to "
          "coast: without a brake a winch under tension pays the tether out)", default=None,
          nullable=True, kind=int, low=0, high=31, low_open=False),
    Param("drum_radius", "m", "winch: drum radius (L = drum angle x radius + offset); "
          "ignored for the hub", default=None, nullable=True, **FINITE),
    Param("vendor_id", "", "identity 0x1018:1 the drive must report (null: not checked)",
          default=None, nullable=True, kind=int, low=0, high=2.0**32),
    Param("product_code", "", "identity 0x1018:2 the drive must report (null: not checked)",
          default=None, nullable=True, kind=int, low=0, high=2.0**32),
)

ANGLE = (
    Param("drive", "", "the drive whose auxiliary encoder input reads the tether angle, or "
          "node: an encoder on a CAN node of its own (ODrive: an idle axis with the encoder)",
          kind=str, choices=(*AXES, OWN_NODE)),
    Param("node_id", "", "drive: node: the encoder's own node id", default=None,
          nullable=True, kind=int, low=0, high=127),
    Param("counts_per_rev", "counts", "counts per revolution of the tether-angle encoder",
          default=4096, **COUNTS),
    Param("position_object", "", "object index of the encoder's position (INT32, counts)",
          default=0x2100, kind=int, low=0x2000, high=0x5FFF, low_open=False),
    Param("velocity_object", "", "object index of the encoder's velocity (INT32, counts/s)",
          default=0x2101, kind=int, low=0x2000, high=0x5FFF, low_open=False),
)

TENSION = (
    Param("drive", "", "the drive whose analog input reads the load cell, or node: a CAN "
          "node of its own (a bridge ADC on a microcontroller) sending each sample as INT32 "
          "counts on can_id", kind=str, choices=(*AXES, OWN_NODE)),
    Param("can_id", "", "drive: node: the CAN id of the load cell's frames", default=None,
          nullable=True, kind=int, low=0, high=0x7FF, low_open=False),
    Param("newtons_per_count", "N", "load-cell scale: newtons per count of the input",
          default=1e-4, **FINITE),
    Param("sample_rate", "Hz", "the cell's own sample rate: an 80 SPS HX711-class cell "
          "holds each sample 12.5 ms", default=1000.0, **FINITE),
    Param("object", "", "object index of the load-cell input (INT32, counts)",
          default=0x2110, kind=int, low=0x2000, high=0x5FFF, low_open=False),
    Param("noise", "N", "the cell's rms noise of one sample, as measured on the rig: the "
          "supervisor judges a slack tether against it (its load_cell_noise, unless given)",
          default=0.0, low=0.0, low_open=False, high=float("inf"), high_open=True),
)

EMULATION = (
    Param("load_cell_noise", "N", "rms noise of each load-cell sample", default=0.0,
          low=0.0, low_open=False, high=float("inf"), high_open=True),
    Param("load_cell_bias", "N", "offset of every load-cell sample", default=0.0,
          low=-float("inf"), high=float("inf"), high_open=True),
    Param("transport_delay", "s", "delay of every TPDO after its SYNC", default=0.0,
          low=0.0, low_open=False, high=1.0),
    Param("seed", "", "seed of the load-cell noise", default=0, kind=int, low=-1, high=2.0**32),
)

ENDPOINT = {"kind": int, "low": 0, "high": 0xFFFF, "low_open": False, "default": None,
            "nullable": True}
ODRIVE_SECTION = (  # CANSimple's RxSdo addresses a setting by its endpoint id, which
    # changes between firmware releases: the ids of the exact release, from its
    # flat_endpoints.json, with the release they belong to (checked with Get_Version)
    Param("firmware", "", "the drives' firmware release, as Get_Version reports it: "
          "major.minor.revision", default="", kind=str),
    Param("enable_watchdog", "", "endpoint id of axis0.config.enable_watchdog (bool)", **ENDPOINT),
    Param("watchdog_timeout", "", "endpoint id of axis0.config.watchdog_timeout (float, s)",
          **ENDPOINT),
    Param("heartbeat_msg_rate_ms", "", "endpoint id of axis0.config.can.heartbeat_msg_rate_ms"
          " (uint32)", **ENDPOINT),
    Param("encoder_msg_rate_ms", "", "endpoint id of axis0.config.can.encoder_msg_rate_ms "
          "(uint32)", **ENDPOINT),
    Param("brake_gpio_num", "", "endpoint id of axis0.mechanical_brake.config.gpio_num "
          "(uint16)", **ENDPOINT),
    Param("control_mode", "", "endpoint id of axis0.controller.config.control_mode (uint8), "
          "read back after Set_Controller_Mode", **ENDPOINT),
    Param("input_mode", "", "endpoint id of axis0.controller.config.input_mode (uint8)",
          **ENDPOINT),
)

ROS2_CONTROL_SECTION = (  # a rig ros2_control already drives: its topics and names
    Param("joint_states_topic", "", "joint_state_broadcaster's sensor_msgs/JointState",
          default="/joint_states", kind=str),
    Param("broadcaster", "", "the node publishing it (the only one trusted)",
          default="joint_state_broadcaster", kind=str),
    Param("hub_joint", "", "the hub's joint (revolute, rad; effort: N m)", default="hub_joint",
          kind=str),
    Param("reel_joint", "", "the winch drum's joint (revolute, rad at the drum: L = L0 + "
          "angle x winch.drum_radius)", default="reel_joint", kind=str),
    Param("swing_joint", "", "the tether angle's joint (rad)", default="tether_swing_joint",
          kind=str),
    Param("hub_controller", "", "an effort_controllers/JointGroupEffortController of the hub "
          "joint: std_msgs/Float64MultiArray on /<name>/commands, N m",
          default="hub_effort_controller", kind=str),
    Param("winch_controller", "", "a velocity_controllers/JointGroupVelocityController of "
          "the reel joint: /<name>/commands, rad/s at the drum",
          default="winch_velocity_controller", kind=str),
    Param("tension_topic", "", "the load cell's geometry_msgs/WrenchStamped "
          "(force_torque_sensor_broadcaster)", default="/tension_broadcaster/wrench", kind=str),
    Param("tension_publisher", "", "the node publishing it (the only one trusted)",
          default="tension_broadcaster", kind=str),
    Param("tension_axis", "", "the force component that is the tether's tension (N)",
          default="z", kind=str, choices=("x", "y", "z")),
)

SECTIONS: dict[str, tuple[Param, ...]] = {
    "bus": BUS, "timing": TIMING, HUB: AXIS, WINCH: AXIS, TETHER_ANGLE: ANGLE,
    "tension": TENSION, "emulation": EMULATION, ODRIVE: ODRIVE_SECTION,
    ROS2_CONTROL: ROS2_CONTROL_SECTION}
TOP = (
    Param("backend", "", "drive protocol", kind=str, choices=BACKENDS),
    Param("emulated", "", "true: `sling run --mode hil` starts the emulated drives, backed "
          "by the core's plant; false: a real bus", kind=bool),
    Param("eds", "", "cia402: the drives' EDS file, relative to the rig file", default="sling_cia402.eds",
          kind=str),
)


@dataclass(frozen=True)
class Axis:
    node_id: int
    gear_ratio: float
    counts_per_rev: int
    rated_torque: float
    max_torque: int
    quick_stop: str
    quick_stop_decel: float
    brake_gpio: int | None
    drum_radius: float | None
    vendor_id: int | None
    product_code: int | None


@dataclass(frozen=True)
class Rig:
    """A validated rig file: each section a mapping of its keys (defaults filled in),
    the axes as `Axis`."""

    path: str
    backend: str
    emulated: bool
    eds: str
    bus: dict
    timing: dict
    hub: Axis
    winch: Axis
    tether_angle: dict
    tension: dict
    emulation: dict
    odrive: dict
    ros2_control: dict

    @property
    def eds_path(self) -> Path:
        return Path(self.path).parent / self.eds

    def axis(self, name: str) -> Axis:
        return getattr(self, name)

    def feedback_timeout(self, control_period: float) -> float:
        """CiA-402 samples on its SYNC: a period; drives on their own clock send the next
        feedback a period after the last, whenever the cycle began: 1.5 periods."""
        return self.timing["feedback_timeout"] or control_period * (1.0 if self.backend == CIA402
                                                                    else 1.5)

    def to_dict(self) -> dict[str, Any]:
        out = {"backend": self.backend, "emulated": self.emulated, "eds": self.eds}
        for name in SECTIONS:
            section = getattr(self, name)
            out[name] = dict(section) if isinstance(section, dict) else {
                f.name: getattr(section, f.name) for f in fields(section)}
        return out


def _check_section(name: str, values: Any, params: tuple[Param, ...]) -> dict:
    if values is None:
        values = {}
    if not isinstance(values, Mapping):
        raise ConfigError(f"{name}: a mapping of keys, not {type(values).__name__}")
    known = {p.name for p in params}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ConfigError(f"unknown key(s) {', '.join(f'{name}.{k}' for k in unknown)}; "
                          f"known in {name}: {', '.join(sorted(known))}")
    out = {}
    for p in params:
        if p.name in values:
            try:
                out[p.name] = p.check(values[p.name])
            except ConfigError as exc:
                raise ConfigError(f"{name}.{exc}") from None
        elif p.default is REQUIRED:
            raise ConfigError(f"missing key {name}.{p.name} ({p.description}; "
                              f"{p.range_text()} {p.unit})".replace(" )", ")"))
        else:
            out[p.name] = p.default
    return out


def rig_from_dict(values: Mapping[str, Any], path: str = "") -> Rig:
    """Validate a rig mapping; ConfigError names the key, the value and the range."""
    if not isinstance(values, Mapping):
        raise ConfigError(f"a rig is a mapping of sections, not {type(values).__name__}")
    unknown = sorted(set(values) - set(SECTIONS) - {p.name for p in TOP})
    if unknown:
        raise ConfigError(f"unknown key(s) {', '.join(map(repr, unknown))}; known: "
                          f"{', '.join([p.name for p in TOP] + list(SECTIONS))}")
    top = {}
    for p in TOP:
        if p.name not in values:
            if p.default is REQUIRED:
                raise ConfigError(f"missing key {p.name!r} ({p.description})")
            top[p.name] = p.default
            continue
        if p.kind is bool:
            if not isinstance(values[p.name], bool):
                raise ConfigError(f"{p.name} = {values[p.name]!r}: must be true or false")
            top[p.name] = values[p.name]
        else:
            top[p.name] = p.check(values[p.name])
    sections = {name: _check_section(name, values.get(name), params)
                for name, params in SECTIONS.items()}
    for name in AXES:
        sections[name] = Axis(**sections[name])
    _cross_check(top, sections, path)
    return Rig(path=path, **top, **sections)


def _cross_check(top: dict, s: dict, path: str) -> None:
    winch, bus = s[WINCH], s["bus"]
    if winch.drum_radius is None:
        raise ConfigError("missing key winch.drum_radius (the winch's drum radius, m)")
    if top["backend"] in CAN_BACKENDS:
        for key in ("interface", "channel"):
            if not bus[key]:
                raise ConfigError(f"missing key bus.{key} (the CAN bus of backend "
                                  f"{top['backend']})")
        for axis in AXES:
            if s[axis].node_id is None:
                raise ConfigError(f"missing key {axis}.node_id (the drive's node id on the bus)")
    if top["backend"] == CIA402:
        _check_cia402(top, s, path)
    elif top["backend"] == ODRIVE:
        _check_odrive(s)
    else:
        for section in (TETHER_ANGLE, "tension"):
            if s[section]["drive"] != OWN_NODE:
                raise ConfigError(f"{section}.drive = {s[section]['drive']!r} with backend "
                                  f"ros2_control: must be {OWN_NODE!r} (its own joint or topic)")
    if winch.quick_stop != QUICK_STOP_HOLD:
        raise ConfigError(f"winch.quick_stop = {winch.quick_stop!r}: must be hold (a winch "
                          "under tension that ramps or coasts pays the tether out)")
    timing = s["timing"]
    if timing["heartbeat_timeout"] < 2 * timing["heartbeat_period"]:
        raise ConfigError(f"timing.heartbeat_timeout = {timing['heartbeat_timeout']:g}: must be "
                          f"at least 2 x timing.heartbeat_period = "
                          f"{2 * timing['heartbeat_period']:g} s (one late heartbeat is no loss)")
    if bus["interface"] == "remote":
        remote_port(bus["channel"])
    if top["emulated"] and bus["interface"] == "socketcan":
        raise ConfigError("bus.interface = 'socketcan' with emulated: true: the emulator "
                          "serves a virtual bus (interface remote or virtual)")


def _check_cia402(top: dict, s: dict, path: str) -> None:
    hub, winch, bus = s[HUB], s[WINCH], s["bus"]
    ids = [hub.node_id, winch.node_id, bus["master_node_id"]]
    if len(set(ids)) < 3 or 0 in ids[:2]:
        raise ConfigError(f"hub.node_id = {hub.node_id}, winch.node_id = {winch.node_id}, "
                          f"bus.master_node_id = {bus['master_node_id']}: the node ids must "
                          "differ, the drives' in [1, 127]")
    for section in (TETHER_ANGLE, "tension"):
        if s[section]["drive"] == OWN_NODE:
            raise ConfigError(f"{section}.drive = {OWN_NODE!r} with backend cia402: this "
                              "backend reads the sensors on a drive's inputs (hub or winch), "
                              "mapped into its TPDO3")
    if not Path(path).parent.joinpath(top["eds"]).is_file():
        raise ConfigError(f"eds = {top['eds']!r}: no such file beside the rig file")


def _check_odrive(s: dict) -> None:
    hub, winch, angle, tension = s[HUB], s[WINCH], s[TETHER_ANGLE], s["tension"]
    for section in (TETHER_ANGLE, "tension"):  # CANSimple carries one encoder per axis
        if s[section]["drive"] != OWN_NODE:
            raise ConfigError(f"{section}.drive = {s[section]['drive']!r} with backend odrive: "
                              f"must be {OWN_NODE!r} (CANSimple carries no auxiliary inputs)")
    missing = [f"odrive.{k}" for k, v in s[ODRIVE].items() if v in (None, "")]
    if missing:
        raise ConfigError(f"missing key(s) {', '.join(missing)}: the drives' firmware release and"
                          " the endpoint ids of its flat_endpoints.json (they change between "
                          "releases)")
    if not re.fullmatch(r"\d+\.\d+\.\d+", s[ODRIVE]["firmware"]):
        raise ConfigError(f"odrive.firmware = {s[ODRIVE]['firmware']!r}: must be "
                          "major.minor.revision, as 0.6.10")
    if angle["node_id"] is None or tension["can_id"] is None:
        raise ConfigError("missing key " + ("tether_angle.node_id" if angle["node_id"] is None
                                            else "tension.can_id") + " (the sensor's own node)")
    ids = [hub.node_id, winch.node_id, angle["node_id"]]
    if len(set(ids)) < 3 or not all(1 <= i <= ODRIVE_MAX_NODE_ID for i in ids):
        raise ConfigError(f"hub.node_id = {hub.node_id}, winch.node_id = {winch.node_id}, "
                          f"tether_angle.node_id = {angle['node_id']}: the node ids must differ,"
                          f" each in [1, {ODRIVE_MAX_NODE_ID}] (CANSimple)")
    if tension["can_id"] >> 5 in ids:
        raise ConfigError(f"tension.can_id = 0x{tension['can_id']:03X}: one of node "
                          f"{tension['can_id'] >> 5}'s CANSimple ids (node id << 5 | command)")
    if winch.brake_gpio is None:
        raise ConfigError("missing key winch.brake_gpio: an ODrive axis coasts when it loses "
                          "communication or is disabled, and a winch under tension that "
                          "coasts pays the tether out; name the GPIO of its brake")


def remote_port(channel: str) -> int:
    """The port of a python-can-remote channel, which must be on this machine's loopback."""
    prefix = "ws://127.0.0.1:"
    port = channel[len(prefix):].rstrip("/") if channel.startswith(prefix) else ""
    if not (port.isdigit() and 1024 <= int(port) <= 65535):
        raise ConfigError(f"bus.channel = {channel!r}: a remote bus must be on this machine, "
                          "ws://127.0.0.1:<port>/ with a port in [1024, 65535]")
    return int(port)


def load_rig(path: str | Path) -> Rig:
    """Read and validate a rig file (ConfigError names the file and the key)."""
    data = read_yaml_file(path, "rig file")
    try:
        return rig_from_dict(data, str(path))
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
