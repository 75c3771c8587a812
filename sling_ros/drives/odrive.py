"""ODrive CANSimple backend (firmware 0.6), over python-can: the host side.

CAN id = node id << 5 | command, little-endian payloads (msg_docs/drives.md).
Bring-up (configure): each node's heartbeat awaited with a deadline; its firmware
(Get_Version) checked against the rig file's, since the endpoint ids RxSdo
addresses settings by belong to one release; each setting written over RxSdo
and read back: the heartbeat and encoder message rates, the watchdog (timeout,
then enabled), the winch's brake GPIO; the controller modes set (hub: torque,
winch: velocity, both passthrough). Activation: CLOSED_LOOP_CONTROL requested and
read back from the heartbeat. Every cycle: a fresh encoder estimate from each
node (sent by the drives at the control period), the hub's torque (Get_Torques,
requested), the load cell's latest sample (a node of its own); each axis is sent
its setpoint every cycle, which is what feeds a 0.6 drive's watchdog, so the
watchdog sees the driver's cycle alive, not a thread of its own.

An ODrive's only reaction to lost communication, a fault or IDLE is to coast: the
hub spins down by itself, the winch is held by its brake (the firmware engages it
whenever the axis is idle). Quick stop has no drive-side ramp here: the driver
switches the hub to velocity control and ramps its setpoint down at
quick_stop_decel each cycle, and holds the winch at rate 0; should the driver die
meanwhile, the watchdog idles both (the hub coasts, the winch brakes). Clear
errors lands in IDLE and nothing re-enables by itself.
"""
from __future__ import annotations

import math
import struct
import threading
import time
from collections import deque

import can

from ..core.dynamics import SlingState
from ..core.safety import LatencyHistogram
from .drive import AxisStatus, Backend, BusErrors, DriveError, RigSample, ramped_down
from .rig import COMMAND_DELAY_CYCLES, HUB, ODRIVE, TETHER_ANGLE, WINCH, Rig
from .scaling import Scaling

# command ids (CANSimple, firmware 0.6)
GET_VERSION, HEARTBEAT, ESTOP, RX_SDO, TX_SDO = 0x00, 0x01, 0x02, 0x04, 0x05
SET_AXIS_STATE, ENCODER_ESTIMATES, SET_CONTROLLER_MODE = 0x07, 0x09, 0x0B
SET_INPUT_VEL, SET_INPUT_TORQUE, CLEAR_ERRORS, GET_TORQUES = 0x0D, 0x0E, 0x18, 0x1C
SETPOINTS = (SET_INPUT_VEL, SET_INPUT_TORQUE)  # what feeds the watchdog
SDO_READ, SDO_WRITE = 0, 1
IDLE, CLOSED_LOOP = 1, 8
AXIS_STATES = {0: "UNDEFINED", 1: "IDLE", 2: "STARTUP_SEQUENCE", 3: "FULL_CALIBRATION_SEQUENCE",
               4: "MOTOR_CALIBRATION", 6: "ENCODER_INDEX_SEARCH", 7: "ENCODER_OFFSET_CALIBRATION",
               8: "CLOSED_LOOP_CONTROL", 9: "LOCKIN_SPIN", 10: "ENCODER_DIR_FIND", 11: "HOMING",
               12: "ENCODER_HALL_POLARITY_CALIBRATION", 13: "ENCODER_HALL_PHASE_CALIBRATION",
               14: "ANTICOGGING_CALIBRATION"}
TORQUE_CONTROL, VELOCITY_CONTROL, PASSTHROUGH = 1, 2, 1
MODES = {HUB: TORQUE_CONTROL, WINCH: VELOCITY_CONTROL}
ERRORS = {0x1: "INITIALIZING", 0x2: "SYSTEM_LEVEL", 0x4: "TIMING_ERROR", 0x8: "MISSING_ESTIMATE",
          0x10: "BAD_CONFIG", 0x20: "DRV_FAULT", 0x40: "MISSING_INPUT",
          0x100: "DC_BUS_OVER_VOLTAGE", 0x200: "DC_BUS_UNDER_VOLTAGE",
          0x400: "DC_BUS_OVER_CURRENT", 0x800: "DC_BUS_OVER_REGEN_CURRENT",
          0x1000: "CURRENT_LIMIT_VIOLATION", 0x2000: "MOTOR_OVER_TEMP",
          0x4000: "INVERTER_OVER_TEMP", 0x8000: "VELOCITY_LIMIT_VIOLATION",
          0x10000: "POSITION_LIMIT_VIOLATION", 0x01000000: "WATCHDOG_TIMER_EXPIRED",
          0x02000000: "ESTOP_REQUESTED", 0x04000000: "SPINOUT_DETECTED",
          0x08000000: "BRAKE_RESISTOR_DISARMED", 0x10000000: "THERMISTOR_DISCONNECTED",
          0x40000000: "CALIBRATION_ERROR"}
DRV_FAULT, WATCHDOG_TIMER_EXPIRED = 0x20, 0x01000000
# the settings the driver writes, by their rig-file key (odrive.*): struct format
ENDPOINT_TYPES = {"enable_watchdog": "?", "watchdog_timeout": "f", "heartbeat_msg_rate_ms": "I",
                  "encoder_msg_rate_ms": "I", "brake_gpio_num": "H", "control_mode": "B",
                  "input_mode": "B"}
ERRORS_KEPT = 10
STALE_TENSION = 3.0  # load-cell sample periods without a frame: the cell is missing


def can_id(node_id: int, command: int) -> int:
    return node_id << 5 | command


def explain_errors(bits: int) -> str:
    """An axis error's bits by name: `0x01000000 WATCHDOG_TIMER_EXPIRED`."""
    names = [name for bit, name in ERRORS.items() if bits & bit]
    unknown = bits & ~sum(ERRORS)
    names += [f"0x{unknown:08X}"] if unknown else []
    return f"0x{bits:08X} {' | '.join(names)}"


def sdo_request(opcode: int, endpoint: int, fmt: str = "", value=None) -> bytes:
    """An RxSdo payload: opcode, endpoint id, reserved, then the value written."""
    head = struct.pack("<BHB", opcode, endpoint, 0)
    return head + (struct.pack("<" + fmt, value) if value is not None else b"")


def version_text(data: bytes) -> tuple[str, str]:
    """(firmware, hardware) from a Get_Version answer."""
    _, hw_major, hw_minor, hw_variant, fw_major, fw_minor, fw_rev, _ = data[:8]
    return f"{fw_major}.{fw_minor}.{fw_rev}", f"{hw_major}.{hw_minor}.{hw_variant}"


class OdriveNode:
    """One CANSimple node seen from the host: what its frames last said."""

    def __init__(self, name: str, node_id: int):
        self.name, self.node_id = name, node_id
        self.lock = threading.Lock()
        self.changed = threading.Condition(self.lock)
        self.error = 0
        self.state = 0  # the axis state, from the heartbeat
        self.last_heartbeat = -math.inf
        self.heartbeats = 0
        self.position = self.velocity = math.nan  # turns, turns/s
        self.estimates = 0  # encoder estimates received
        self.torque = 0.0  # the torque estimate (N m at the motor)
        self.torques = 0
        self.version: bytes | None = None
        self.sdo: dict[int, bytes] = {}  # endpoint id -> the value bytes of its last TxSdo
        self.errors: deque[str] = deque(maxlen=ERRORS_KEPT)

    def on_frame(self, command: int, data: bytes) -> None:
        with self.changed:
            if command == HEARTBEAT and len(data) >= 5:
                error, state = struct.unpack_from("<IB", data)
                if error and error != self.error:
                    self.errors.append(f"axis error {explain_errors(error)}")
                self.error, self.state = error, state
                self.last_heartbeat = time.monotonic()
                self.heartbeats += 1
            elif command == ENCODER_ESTIMATES and len(data) == 8:
                self.position, self.velocity = struct.unpack("<ff", data)
                self.estimates += 1
            elif command == GET_TORQUES and len(data) == 8:
                self.torque = struct.unpack_from("<f", data, 4)[0]
                self.torques += 1
            elif command == GET_VERSION and len(data) == 8:
                self.version = bytes(data)
            elif command == TX_SDO and len(data) >= 4:
                self.sdo[struct.unpack_from("<H", data, 1)[0]] = bytes(data[4:])
            else:
                return
            self.changed.notify_all()

    def wait(self, condition, timeout: float) -> bool:
        with self.changed:
            return self.changed.wait_for(condition, timeout)


class OdriveBackend(Backend):
    """The rig's ODrive axes (hub, winch), its tether-angle encoder node and load cell."""

    command_delay_cycles = COMMAND_DELAY_CYCLES[ODRIVE]
    paced_by_drives = True

    def __init__(self, rig: Rig, control_period: float):
        self.rig, self.period = rig, control_period
        self.scale = Scaling(rig)
        self.timing = rig.timing
        self.nodes = {HUB: OdriveNode(HUB, rig.hub.node_id),
                      WINCH: OdriveNode(WINCH, rig.winch.node_id),
                      TETHER_ANGLE: OdriveNode(TETHER_ANGLE, rig.tether_angle["node_id"])}
        self.by_id = {n.node_id: n for n in self.nodes.values()}
        self.tension_id = rig.tension["can_id"]
        self.tension_counts: int | None = None
        self.tension_time = -math.inf
        self.bus: can.BusABC | None = None
        self.notifier: can.Notifier | None = None
        self.send_lock = threading.Lock()
        self.setpoint = {HUB: 0.0, WINCH: 0.0}  # hub N m (or turns/s when stopping), winch turns/s
        self.stopping = False  # quick stop: the driver ramps the hub down, holds the winch
        self.fed = False  # a setpoint went out since the last cycle
        self.last_feed = None
        self.heartbeat_gap = 0.0  # s, the longest between two cycles' setpoints (the watchdog's feed)
        self.origin: dict[str, float] = {}  # positions (turns) at activation
        self.zero = (0.0, 0.0)  # (hub angle, tether length) at activation
        self.command_latency = LatencyHistogram()  # cycle start -> both setpoints on the bus
        self.sync_time = None
        self.cycles = self.missed = 0
        self.seen = {name: 0 for name in self.nodes}  # estimates counted at the last cycle
        self._beats = {name: 0 for name in self.nodes}  # heartbeats before a state request

    # the bus
    def _on_message(self, msg: can.Message) -> None:
        if msg.is_remote_frame or msg.is_error_frame:
            return
        if msg.arbitration_id == self.tension_id and len(msg.data) >= 4:
            self.tension_counts = struct.unpack_from("<i", msg.data)[0]
            self.tension_time = time.monotonic()
            return
        node = self.by_id.get(msg.arbitration_id >> 5)
        if node is not None:
            node.on_frame(msg.arbitration_id & 0x1F, bytes(msg.data))

    def _send(self, name: str, command: int, data: bytes = b"", remote: bool = False) -> None:
        msg = can.Message(arbitration_id=can_id(self.nodes[name].node_id, command), data=data,
                          is_extended_id=False, is_remote_frame=remote, dlc=8 if remote else None)
        try:
            with self.send_lock:
                self.bus.send(msg)
        except (can.CanError, OSError) as exc:  # python-can-remote: its socket's errors too
            raise DriveError(f"{name}: sending command 0x{command:02X}: {exc}") from None

    def _sdo_write(self, name: str, key: str, value) -> None:
        """Write a setting over RxSdo and read it back."""
        self._send(name, RX_SDO, sdo_request(SDO_WRITE, self.rig.odrive[key], ENDPOINT_TYPES[key],
                                             value))
        self._sdo_check(name, key, value)

    def _sdo_check(self, name: str, key: str, value) -> None:
        """Read a setting over RxSdo: it must be `value`."""
        endpoint, fmt = self.rig.odrive[key], ENDPOINT_TYPES[key]
        node = self.nodes[name]
        with node.lock:
            node.sdo.pop(endpoint, None)
        self._send(name, RX_SDO, sdo_request(SDO_READ, endpoint))
        if not node.wait(lambda: endpoint in node.sdo, self.timing["sdo_timeout"]):
            raise DriveError(f"{name} (node {node.node_id}): no TxSdo answer for endpoint "
                             f"{endpoint} ({key}) within {self.timing['sdo_timeout']:g} s (the "
                             f"endpoint ids of odrive.firmware {self.rig.odrive['firmware']}?)")
        held = struct.unpack_from("<" + fmt, node.sdo[endpoint])[0]
        same = math.isclose(held, value, rel_tol=1e-6) if fmt == "f" else held == value
        if not same:
            raise DriveError(f"{name}: endpoint {endpoint} ({key}) reads back {held!r}, not "
                             f"{value!r}")

    def _await_state(self, name: str, state: int) -> None:
        node = self.nodes[name]
        timeout = self.timing["state_timeout"]
        if not node.wait(lambda: node.state == state and node.heartbeats > self._beats[name],
                         timeout):
            error = f", axis error {explain_errors(node.error)}" if node.error else ""
            raise DriveError(f"{name}: not in {AXIS_STATES[state]} within {timeout:g} s (axis "
                             f"state {AXIS_STATES.get(node.state, node.state)}{error})")

    def _request_state(self, name: str, state: int) -> None:
        node = self.nodes[name]
        with node.lock:
            self._beats[name] = node.heartbeats + 1  # a heartbeat sent after the request
        self._send(name, SET_AXIS_STATE, struct.pack("<I", state))

    # lifecycle
    def configure(self) -> dict[str, dict]:
        bus = self.rig.bus
        try:
            self.bus = can.Bus(interface=bus["interface"], channel=bus["channel"],
                               bitrate=bus["bitrate"], receive_own_messages=False)
        except Exception as exc:  # python-can raises several kinds: name the bus
            raise DriveError(f"cannot open the CAN bus {bus['interface']}:{bus['channel']}: "
                             f"{exc}") from None
        self.bus_errors = BusErrors()
        self.notifier = can.Notifier(self.bus, [self._on_message, self.bus_errors])
        deadline = time.monotonic() + self.timing["boot_timeout"]
        identity = {}
        for name, node in self.nodes.items():
            if not node.wait(lambda: node.heartbeats > 0, max(0.0, deadline - time.monotonic())):
                raise DriveError(f"{name} (node {node.node_id}): no heartbeat within "
                                 f"{self.timing['boot_timeout']:g} s (is it powered and on this"
                                 " bus, at this bitrate and node id?)")
            identity[name] = self._identify(name)
        rate_ms = max(1, round(1000 * self.period))
        for name in self.nodes:
            self._sdo_write(name, "heartbeat_msg_rate_ms", round(1000 * self.timing["heartbeat_period"]))
            self._sdo_write(name, "encoder_msg_rate_ms", rate_ms)
        for name in (HUB, WINCH):
            node = self.nodes[name]
            if node.error:
                raise DriveError(f"{name}: axis error {explain_errors(node.error)}: recover "
                                 "(clear errors) first")
            if node.state != IDLE:
                self._request_state(name, IDLE)
                self._await_state(name, IDLE)
            self._sdo_write(name, "watchdog_timeout", self.timing["heartbeat_timeout"])
            self._sdo_write(name, "enable_watchdog", True)
        self._sdo_write(WINCH, "brake_gpio_num", self.rig.winch.brake_gpio)
        self._set_modes()
        return identity

    def _identify(self, name: str) -> dict:
        node = self.nodes[name]
        node.version = None
        self._send(name, GET_VERSION, remote=True)
        if not node.wait(lambda: node.version is not None, self.timing["sdo_timeout"]):
            raise DriveError(f"{name} (node {node.node_id}): no Get_Version answer within "
                             f"{self.timing['sdo_timeout']:g} s")
        firmware, hardware = version_text(node.version)
        if firmware != self.rig.odrive["firmware"]:
            raise DriveError(f"{name} (node {node.node_id}): firmware {firmware}, the rig file's "
                             f"endpoint ids are of odrive.firmware {self.rig.odrive['firmware']}")
        return {"firmware": firmware, "hardware": hardware}

    def _set_modes(self) -> None:
        for name, mode in MODES.items():
            self._send(name, SET_CONTROLLER_MODE, struct.pack("<II", mode, PASSTHROUGH))
            self._sdo_check(name, "control_mode", mode)
            self._sdo_check(name, "input_mode", PASSTHROUGH)
        self.setpoint = {HUB: 0.0, WINCH: 0.0}
        self.stopping = False

    def activate(self, length_at_zero: float, angle_at_zero: float) -> None:
        self.zero = (angle_at_zero, length_at_zero)
        self.origin = {}
        self.enable()
        self.await_whole_feedback(self.timing["state_timeout"], self.period)

    def enable(self) -> None:
        for name in (HUB, WINCH):
            node = self.nodes[name]
            if node.error:
                raise DriveError(f"{name}: axis error {explain_errors(node.error)}: recover "
                                 "(clear errors) first, then enable")
        self._set_modes()
        self._feed()
        for name in (HUB, WINCH):
            self._request_state(name, CLOSED_LOOP)
        for name in (HUB, WINCH):
            self._await_state(name, CLOSED_LOOP)

    def disable(self) -> None:
        self.stopping = False
        for name in (HUB, WINCH):
            self._request_state(name, IDLE)  # hub: coasts; winch: the brake engages
        for name in (HUB, WINCH):
            self._await_state(name, IDLE)

    def quick_stop(self) -> None:
        hub = self.nodes[HUB]
        self._send(HUB, SET_CONTROLLER_MODE, struct.pack("<II", VELOCITY_CONTROL, PASSTHROUGH))
        with hub.lock:
            rate = hub.velocity if math.isfinite(hub.velocity) else 0.0
        self.setpoint = {HUB: rate, WINCH: 0.0}  # from the hub's rate now, ramped down
        self.stopping = True
        self._feed()

    def fault_reset(self) -> None:
        self.stopping = False
        for name in (HUB, WINCH):
            with self.nodes[name].lock:
                self._beats[name] = self.nodes[name].heartbeats + 1
            self._send(name, CLEAR_ERRORS, bytes([0]))
        for name in (HUB, WINCH):
            node = self.nodes[name]
            if not node.wait(lambda: node.heartbeats > self._beats[name] and not node.error,
                             self.timing["state_timeout"]):
                raise DriveError(f"{name}: errors not cleared within "
                                 f"{self.timing['state_timeout']:g} s "
                                 f"({explain_errors(node.error)})")
            if node.state != IDLE:  # clear errors never re-enables; an axis left enabled is idled
                self._request_state(name, IDLE)
                self._await_state(name, IDLE)

    # the cycle
    def _feed(self) -> None:
        """Each axis's setpoint: what it applies, and the watchdog's feed."""
        hub, winch = self.setpoint[HUB], self.setpoint[WINCH]
        if self.stopping:
            self._send(HUB, SET_INPUT_VEL, struct.pack("<ff", hub, 0.0))
        else:
            self._send(HUB, SET_INPUT_TORQUE, struct.pack("<f", hub))
        self._send(WINCH, SET_INPUT_VEL, struct.pack("<ff", winch, 0.0))
        now = time.monotonic()
        if self.last_feed is not None:
            self.heartbeat_gap = max(self.heartbeat_gap, now - self.last_feed)
        self.last_feed, self.fed = now, True

    def cycle(self) -> RigSample:
        """The newest estimates of every node, the hub's torque; each axis fed. The
        sample's time is when its last estimate came."""
        start = time.monotonic()
        self._send(HUB, GET_TORQUES, remote=True)
        if self.stopping:  # the quick-stop ramp of the hub's setpoint, in motor turns/s
            self.setpoint[HUB] = ramped_down(
                self.setpoint[HUB], self.rig.hub.quick_stop_decel / self.scale.rad_per_hub_turn,
                self.period)
        if self.stopping or not self.fed:
            self._feed()
        self.fed = False
        deadline = start + self.rig.feedback_timeout(self.period)
        fresh = {}
        for name, node in self.nodes.items():
            node.wait(lambda: node.estimates > self.seen[name], max(0.0, deadline - time.monotonic()))
            with node.lock:
                fresh[name] = node.estimates > self.seen[name]
                self.seen[name] = node.estimates
        self.sync_time = time.monotonic()
        missing = [name for name, ok in fresh.items() if not ok]
        if time.monotonic() - self.tension_time > STALE_TENSION / self.rig.tension["sample_rate"]:
            missing.append("tension")
        self.cycles += 1
        self.missed += bool(missing)
        values = {}
        for name, node in self.nodes.items():
            with node.lock:
                values[name] = (node.position, node.velocity)
        unseen = [n for n, (p, _) in values.items() if math.isnan(p)]
        if unseen:
            raise DriveError(f"no encoder estimate from {', '.join(unseen)} within "
                             f"{self.rig.feedback_timeout(self.period):g} s")
        for name, (position, _) in values.items():
            self.origin.setdefault(name, position)
        s = self.scale
        hub, winch, angle = values[HUB], values[WINCH], values[TETHER_ANGLE]
        state = SlingState(
            theta=self.zero[0] + (hub[0] - self.origin[HUB]) * s.rad_per_hub_turn,
            theta_dot=hub[1] * s.rad_per_hub_turn,
            phi=angle[0] * 2.0 * math.pi, phi_dot=angle[1] * 2.0 * math.pi,
            length=self.zero[1] + (winch[0] - self.origin[WINCH]) * s.m_per_winch_turn,
            length_rate=winch[1] * s.m_per_winch_turn)
        with self.nodes[HUB].lock:
            torque = s.hub_torque_of_motor(self.nodes[HUB].torque)
        tension = s.tension(self.tension_counts or 0)
        return RigSample(self.sync_time, state, torque, tension, tuple(missing))

    def command(self, torque: float, winch_rate: float) -> None:
        if self.stopping:  # the quick stop is in charge until enable
            return
        self.setpoint = {HUB: self.scale.hub_motor_torque(torque),
                         WINCH: winch_rate / self.scale.m_per_winch_turn}
        self._feed()
        if self.sync_time is not None:
            self.command_latency.add(time.monotonic() - self.sync_time)

    def status(self) -> dict[str, AxisStatus]:
        out = {}
        for name in (HUB, WINCH):
            node = self.nodes[name]
            with node.lock:
                state = AXIS_STATES.get(node.state, f"state {node.state}")
                operating = node.state == CLOSED_LOOP and not node.error and not self.stopping
                out[name] = AxisStatus(
                    state=f"{state} (quick stop)" if self.stopping and node.state == CLOSED_LOOP
                    else state, mode=VELOCITY_CONTROL if self.stopping else MODES[name],
                    error_code=node.error, emcy=list(node.errors),
                    heartbeat_age=time.monotonic() - node.last_heartbeat, nmt="-",
                    operating=operating, faulted=bool(node.error))
        return out

    def close(self) -> None:
        if self.notifier is not None:
            self.notifier.stop(timeout=1.0)
            self.notifier = None
        if self.bus is not None:
            self.bus.shutdown()
            self.bus = None
