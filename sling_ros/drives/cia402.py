"""CANopen CiA-402 backend (python-canopen over python-can): the master side.

Bring-up (configure): NMT reset of each drive, its boot-up awaited (the master's
NMT state polled with a deadline: `wait_for_bootup` can miss a boot-up followed at
once by a heartbeat), identity 0x1018 checked against the rig file, heartbeat
producer 0x1017 and consumer 0x1016 (the master's heartbeat), the
communication-loss action 0x6007 (quick stop), quick-stop option 0x605A per axis,
rated and max torque, the mode of operation (hub 10 CST, winch 9 CSV) read back
from 0x6061, and the PDO map written over SDO in PRE-OPERATIONAL and read back.
Activation: master heartbeat on, NMT operational, each axis walked through the
CiA-402 state machine to OPERATION ENABLED with the statusword read back at every
step. Every cycle: one SYNC, every drive's TPDOs awaited until feedback_timeout,
the commands written as RPDOs (applied by the drives at the next SYNC).

A fault reset lands in SWITCH ON DISABLED and nothing re-enables by itself
(python-canopen's BaseNode402.reset_from_fault goes back to OPERATION ENABLED;
this backend does not use BaseNode402). SDO requests are made from the caller's
thread only, never from a PDO or EMCY callback (they run on the bus's notifier).
"""
from __future__ import annotations

import threading
import time
from collections import deque

import can
import canopen
from canopen.emcy import EmcyError

from ..core.dynamics import SlingState
from ..core.safety import LatencyHistogram
from .drive import AxisStatus, Backend, BusErrors, DriveError, RigSample
from .rig import CIA402, COMMAND_DELAY_CYCLES, HUB, QUICK_STOP_RAMP, WINCH, Rig
from .scaling import Scaling, unwrap

# CiA-402 controlword commands
CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE, CW_DISABLE_VOLTAGE = 0x06, 0x07, 0x0F, 0x00
CW_QUICK_STOP, CW_FAULT_RESET = 0x02, 0x80
# states as the statusword shows them: (mask, value)
NOT_READY, SWITCH_ON_DISABLED, READY, SWITCHED_ON = ("NOT READY TO SWITCH ON", "SWITCH ON DISABLED",
                                                     "READY TO SWITCH ON", "SWITCHED ON")
ENABLED, QUICK_STOP_ACTIVE = "OPERATION ENABLED", "QUICK STOP ACTIVE"
FAULT_REACTION, FAULT = "FAULT REACTION ACTIVE", "FAULT"
STATES = ((0x4F, 0x00, NOT_READY), (0x4F, 0x40, SWITCH_ON_DISABLED), (0x6F, 0x21, READY),
          (0x6F, 0x23, SWITCHED_ON), (0x6F, 0x27, ENABLED), (0x6F, 0x07, QUICK_STOP_ACTIVE),
          (0x4F, 0x0F, FAULT_REACTION), (0x4F, 0x08, FAULT))
STATUSWORDS = {name: value for _, value, name in STATES}
MODE_CSV, MODE_CST = 9, 10  # cyclic synchronous velocity / torque
MODES = {HUB: MODE_CST, WINCH: MODE_CSV}
# 0x605A: 2 = ramp, then SWITCH ON DISABLED; 6 = ramp (the winch: to rate 0) and stay
QUICK_STOP_OPTION = {QUICK_STOP_RAMP: 2, "hold": 6}
ABORT_QUICK_STOP = 3  # 0x6007: on lost communication, the quick stop
# a frame the bus cannot send (socketcan: bus off, a full queue; python-can-remote: its
# socket) is a DriveError like any other failure of a drive, never a crashed cycle
SEND_ERRORS = (can.CanError, OSError)
NMT_RESET_NODE = 0x81
EMCY_KEPT = 10
# The PDO map (transmission type 1: every SYNC); TPDO3 carries the auxiliary inputs
# of the drive the rig names for them.
CONTROLWORD, STATUSWORD, MODE_DISPLAY = 0x6040, 0x6041, 0x6061
TARGET = {HUB: 0x6071, WINCH: 0x60FF}  # target torque (per mille), velocity (counts/s)
POSITION, VELOCITY, TORQUE = 0x6064, 0x606C, 0x6077


def state_of(statusword: int) -> str:
    """The CiA-402 state a statusword shows."""
    for mask, value, name in STATES:
        if statusword & mask == value:
            return name
    return f"unknown (statusword 0x{statusword:04X})"


def explain_emcy(code: int) -> str:
    return f"0x{code:04X} {EmcyError(code, 0, b'', 0.0).get_desc() or 'vendor-specific'}"


class Cia402Axis:
    """One drive seen from the master: SDO set-up, the state machine, its feedback."""

    def __init__(self, network: canopen.Network, name: str, rig: Rig):
        self.name, self.axis, self.timing = name, rig.axis(name), rig.timing
        self.node = network.add_node(self.axis.node_id, str(rig.eds_path))
        self.node.sdo.RESPONSE_TIMEOUT = self.timing["sdo_timeout"]
        self.tpdos = [POSITION, VELOCITY]  # what its TPDO2 carries; TPDO3 below
        self.aux = []
        if rig.tether_angle["drive"] == name:
            self.aux += [rig.tether_angle["position_object"], rig.tether_angle["velocity_object"]]
        if rig.tension["drive"] == name:
            self.aux.append(rig.tension["object"])
        self.controlword = CW_DISABLE_VOLTAGE  # what RPDO1 carries every cycle
        self.values: dict[int, int] = {}  # the latest TPDO values by object index
        self.received: set[int] = set()  # TPDOs (1..3) of the current cycle
        self.lock = threading.Lock()
        self.emcy: deque[str] = deque(maxlen=EMCY_KEPT)
        self.error_code = self.error_register = 0  # of the last EMCY (0x1001 in it)
        self.last_heartbeat = -float("inf")
        self.node.emcy.add_callback(self._on_emcy)
        self.node.nmt.add_heartbeat_callback(self._on_heartbeat)

    # callbacks (the notifier thread: no SDO here)
    def _on_emcy(self, error: EmcyError) -> None:
        with self.lock:
            self.error_code, self.error_register = error.code, error.register
            if error.code:
                self.emcy.append(f"EMCY {explain_emcy(error.code)}")

    def _on_heartbeat(self, state: int) -> None:
        self.last_heartbeat = time.monotonic()

    def _on_tpdo(self, number: int):
        def take(pdo_map) -> None:
            with self.lock:
                for var in pdo_map.map:
                    self.values[var.index] = var.raw
                self.received.add(number)
        return take

    @property
    def expected(self) -> set[int]:
        return {1, 2, 3} if self.aux else {1, 2}

    # bring-up
    def boot(self, deadline: float) -> None:
        self.node.nmt.send_command(NMT_RESET_NODE)  # master-side state INITIALISING now
        while self.node.nmt.state == "INITIALISING":
            if time.monotonic() > deadline:
                raise DriveError(f"{self.name} (node {self.axis.node_id}): no boot-up or "
                                 f"heartbeat within {self.timing['boot_timeout']:g} s of an NMT "
                                 "reset (is it powered and on this bus, at this bitrate?)")
            time.sleep(0.01)

    def sdo_write(self, index: int, sub: int | None, value: int) -> None:
        try:
            obj = self.node.sdo[index] if sub is None else self.node.sdo[index][sub]
            obj.raw = value
        except (canopen.SdoAbortedError, canopen.SdoCommunicationError, *SEND_ERRORS) as exc:
            raise DriveError(f"{self.name}: writing 0x{index:04X}"
                             f"{'' if sub is None else f':{sub}'} = {value}: {exc}") from None

    def sdo_read(self, index: int, sub: int | None = None) -> int:
        try:
            return (self.node.sdo[index] if sub is None else self.node.sdo[index][sub]).raw
        except (canopen.SdoAbortedError, canopen.SdoCommunicationError, *SEND_ERRORS) as exc:
            raise DriveError(f"{self.name}: reading 0x{index:04X}"
                             f"{'' if sub is None else f':{sub}'}: {exc}") from None

    def configure(self, rig: Rig, scale: Scaling) -> dict:
        a, t = self.axis, self.timing
        identity = {key: self.sdo_read(0x1018, sub) for sub, key in
                    ((1, "vendor_id"), (2, "product_code"), (3, "revision"), (4, "serial"))}
        for key in ("vendor_id", "product_code"):
            want = getattr(a, key)
            if want is not None and identity[key] != want:
                raise DriveError(f"{self.name} (node {a.node_id}): 0x1018 {key} is "
                                 f"0x{identity[key]:08X}, the rig file names 0x{want:08X}: "
                                 "another drive at this node id?")
        master = rig.bus["master_node_id"]
        self.sdo_write(0x1017, None, round(1000 * t["heartbeat_period"]))
        self.sdo_write(0x1016, 1, master << 16 | round(1000 * t["heartbeat_timeout"]))
        self.sdo_write(0x6007, None, ABORT_QUICK_STOP)
        self.sdo_write(0x605A, None, QUICK_STOP_OPTION[a.quick_stop])
        self.sdo_write(0x6076, None, round(1000 * a.rated_torque))  # mN m
        self.sdo_write(0x6072, None, a.max_torque)
        if self.name == HUB:  # the quick-stop ramp, in motor counts/s^2
            self.sdo_write(0x6085, None, round(a.quick_stop_decel / scale.rad_per_hub_count))
        self.sdo_write(TARGET[self.name], None, 0)
        self.sdo_write(CONTROLWORD, None, CW_DISABLE_VOLTAGE)
        self.sdo_write(0x6060, None, MODES[self.name])
        self._await(lambda: self.sdo_read(MODE_DISPLAY) == MODES[self.name],
                    f"mode of operation {MODES[self.name]} in 0x6061")
        self._map_pdos()
        return identity

    def _map_pdos(self) -> None:
        layout = {
            ("rpdo", 1): [CONTROLWORD, TARGET[self.name]],
            ("tpdo", 1): [STATUSWORD, MODE_DISPLAY, TORQUE],
            ("tpdo", 2): self.tpdos,
            ("tpdo", 3): self.aux,
        }
        for (kind, number), objects in [*layout.items(), (("rpdo", 2), [])]:
            pdo_map = getattr(self.node, kind)[number]
            pdo_map.clear()
            for index in objects:
                pdo_map.add_variable(index)
            pdo_map.cob_id = (0x200 if kind == "rpdo" else 0x180) + 0x100 * (number - 1) \
                + self.axis.node_id
            pdo_map.trans_type = 1
            pdo_map.enabled = bool(objects)
            try:
                pdo_map.save()
                pdo_map.read()  # read back what the drive holds now
            except (canopen.SdoAbortedError, canopen.SdoCommunicationError) as exc:
                raise DriveError(f"{self.name}: mapping {kind.upper()}{number} "
                                 f"{[hex(i) for i in objects]}: {exc}") from None
            held = [v.index for v in pdo_map.map] if pdo_map.enabled else []
            if held != objects:
                raise DriveError(f"{self.name}: {kind.upper()}{number} reads back "
                                 f"{[hex(i) for i in held]}, not {[hex(i) for i in objects]}")
            if kind == "tpdo" and objects:
                pdo_map.add_callback(self._on_tpdo(number))

    # the state machine, walked explicitly with read-back
    def state(self) -> str:
        return state_of(self.sdo_read(STATUSWORD))

    def _await(self, condition, what: str) -> None:
        deadline = time.monotonic() + self.timing["state_timeout"]
        while not condition():
            if time.monotonic() > deadline:
                raise DriveError(f"{self.name}: no {what} within "
                                 f"{self.timing['state_timeout']:g} s (state {self.state()}"
                                 f"{', ' + self.emcy[-1] if self.emcy else ''})")
            time.sleep(0.005)

    def _go(self, controlword: int, target: str) -> None:
        self.controlword = controlword
        self.sdo_write(CONTROLWORD, None, controlword)
        self._await(lambda: self.state() == target, target)

    def enable(self) -> None:
        state = self.state()
        if state in (FAULT, FAULT_REACTION):
            raise DriveError(f"{self.name}: in {state} ({self.emcy[-1] if self.emcy else 'no EMCY'}):"
                             " recover (fault reset) first, then enable")
        if state == ENABLED:
            return
        self.sdo_write(TARGET[self.name], None, 0)
        if state != SWITCH_ON_DISABLED and state != READY and state != SWITCHED_ON:
            self._go(CW_DISABLE_VOLTAGE, SWITCH_ON_DISABLED)  # e.g. from QUICK STOP ACTIVE
            state = SWITCH_ON_DISABLED
        if state == SWITCH_ON_DISABLED:
            self._go(CW_SHUTDOWN, READY)
            state = READY
        if state == READY:
            self._go(CW_SWITCH_ON, SWITCHED_ON)
        self._go(CW_ENABLE, ENABLED)

    def disable(self) -> None:
        if self.state() in (ENABLED, SWITCHED_ON, QUICK_STOP_ACTIVE):
            self._go(CW_SHUTDOWN, READY)
        self.controlword = CW_SHUTDOWN

    def quick_stop(self) -> None:
        self.controlword = CW_QUICK_STOP
        self.sdo_write(CONTROLWORD, None, CW_QUICK_STOP)

    def fault_reset(self) -> None:
        self.controlword = CW_DISABLE_VOLTAGE  # nothing re-enables by itself
        self.sdo_write(CONTROLWORD, None, CW_DISABLE_VOLTAGE)
        self.sdo_write(CONTROLWORD, None, CW_FAULT_RESET)  # the rising edge of bit 7
        self.sdo_write(CONTROLWORD, None, CW_DISABLE_VOLTAGE)
        self._await(lambda: self.state() == SWITCH_ON_DISABLED, SWITCH_ON_DISABLED)
        with self.lock:
            self.error_code = self.error_register = 0

    def command(self, target: int) -> None:
        pdo_map = self.node.rpdo[1]
        pdo_map[CONTROLWORD].raw = self.controlword
        pdo_map[TARGET[self.name]].raw = target
        try:
            pdo_map.transmit()
        except SEND_ERRORS as exc:
            raise DriveError(f"{self.name}: sending its RPDO: {exc}") from None

    def status(self) -> AxisStatus:
        with self.lock:
            sw = self.values.get(STATUSWORD)
            return AxisStatus(
                state=state_of(sw) if sw is not None else "unknown",
                mode=self.values.get(MODE_DISPLAY, 0), error_code=self.error_code,
                error_register=self.error_register,
                emcy=list(self.emcy), heartbeat_age=time.monotonic() - self.last_heartbeat,
                nmt=self.node.nmt.state, operating=sw is not None and state_of(sw) == ENABLED,
                faulted=sw is not None and state_of(sw) in (FAULT, FAULT_REACTION))


class Cia402Backend(Backend):
    """The rig's two CiA-402 drives on one CAN bus."""

    command_delay_cycles = COMMAND_DELAY_CYCLES[CIA402]

    def __init__(self, rig: Rig, control_period: float):
        self.rig, self.period = rig, control_period
        self.scale = Scaling(rig)
        self.network = canopen.Network()
        self.bus_errors = BusErrors()
        self.network.listeners.append(self.bus_errors)  # the Notifier that connect starts
        self.axes = {name: Cia402Axis(self.network, name, rig) for name in (HUB, WINCH)}
        self.silent = threading.Event()  # set: the heartbeat stops
        self.heartbeat_gap = 0.0  # s, the longest between two of our heartbeats
        self.heartbeat: threading.Thread | None = None
        self.origin: dict[str, int] = {}  # raw positions at activation
        self.counts = {}  # unwrapped positions
        self.zero = (0.0, 0.0)  # (hub angle, tether length) at activation
        self.command_latency = LatencyHistogram()  # SYNC -> both commands on the bus
        self.sync_time = None
        self.cycles = self.missed = 0
        self.connected = False

    def configure(self) -> dict[str, dict]:
        bus = self.rig.bus
        try:
            self.network.connect(interface=bus["interface"], channel=bus["channel"],
                                 bitrate=bus["bitrate"])
        except Exception as exc:  # python-can raises several kinds: name the bus
            raise DriveError(f"cannot open the CAN bus {bus['interface']}:{bus['channel']}: "
                             f"{exc}") from None
        self.connected = True
        deadline = time.monotonic() + self.rig.timing["boot_timeout"]
        for axis in self.axes.values():
            axis.boot(deadline)
        return {name: axis.configure(self.rig, self.scale) for name, axis in self.axes.items()}

    def activate(self, length_at_zero: float, angle_at_zero: float) -> None:
        self.silent.clear()
        self.heartbeat = threading.Thread(target=self._beat, name="master-heartbeat", daemon=True)
        self.heartbeat.start()
        for axis in self.axes.values():
            axis.node.nmt.state = "OPERATIONAL"
        self.zero = (angle_at_zero, length_at_zero)
        self.enable()
        self.await_whole_feedback(self.rig.timing["state_timeout"], self.period)

    def _beat(self) -> None:
        """The master's heartbeat, from this process's own thread: a bus's periodic task
        may run elsewhere (python-can-remote runs it in the bridge), and would go on
        beating for a driver that is stopped or dead."""
        cob_id, period = 0x700 + self.rig.bus["master_node_id"], self.rig.timing["heartbeat_period"]
        last = None
        while True:
            try:
                self.network.send_message(cob_id, bytes([0x05]))  # OPERATIONAL
            except Exception:  # the bus went away: the drives' consumer acts
                return
            now = time.monotonic()
            if last is not None:
                self.heartbeat_gap = max(self.heartbeat_gap, now - last)
            last = now
            if self.silent.wait(period):
                return

    def cycle(self) -> RigSample:
        """Send a SYNC, wait for the TPDOs, convert."""
        for axis in self.axes.values():
            with axis.lock:
                axis.received.clear()
        try:
            self.network.sync.transmit()
        except SEND_ERRORS as exc:
            raise DriveError(f"sending SYNC: {exc}") from None
        self.sync_time = time.monotonic()
        deadline = self.sync_time + self.rig.feedback_timeout(self.period)
        while any(a.received != a.expected for a in self.axes.values()) and \
                time.monotonic() < deadline:
            time.sleep(0.0002)
        missing = tuple(n for n, a in self.axes.items() if a.received != a.expected)
        self.cycles += 1
        self.missed += bool(missing)
        values = {}
        for name, axis in self.axes.items():
            with axis.lock:
                values[name] = dict(axis.values)
        if any(POSITION not in v for v in values.values()):
            raise DriveError(f"no position feedback from {', '.join(n for n, v in values.items() if POSITION not in v)}"
                             f" within {self.rig.feedback_timeout(self.period):g} s of a SYNC")
        for name in self.axes:
            raw = values[name][POSITION]
            if name not in self.origin:
                self.origin[name] = self.counts[name] = raw
            self.counts[name] = unwrap(self.counts[name], raw)
        s, angle, tension = self.scale, self.rig.tether_angle, self.rig.tension
        hub, winch = values[HUB], values[WINCH]
        aux = values[angle["drive"]]
        state = SlingState(
            theta=self.zero[0] + s.hub_angle(self.counts[HUB] - self.origin[HUB]),
            theta_dot=s.hub_rate(hub[VELOCITY]),
            phi=s.tether_angle(aux.get(angle["position_object"], 0)),
            phi_dot=s.tether_angle(aux.get(angle["velocity_object"], 0)),
            length=s.length(self.counts[WINCH] - self.origin[WINCH], self.zero[1]),
            length_rate=s.length_rate(winch[VELOCITY]))
        return RigSample(self.sync_time, state, s.hub_torque(hub.get(TORQUE, 0)),
                         s.tension(values[tension["drive"]].get(tension["object"], 0)), missing)

    def command(self, torque: float, winch_rate: float) -> None:
        self.axes[HUB].command(self.scale.hub_torque_command(torque))
        self.axes[WINCH].command(self.scale.winch_rate_command(winch_rate))
        if self.sync_time is not None:
            self.command_latency.add(time.monotonic() - self.sync_time)

    def enable(self) -> None:
        for axis in self.axes.values():
            axis.enable()

    def disable(self) -> None:
        for axis in self.axes.values():
            axis.disable()

    def quick_stop(self) -> None:
        for axis in self.axes.values():
            axis.quick_stop()

    def fault_reset(self) -> None:
        for axis in self.axes.values():
            axis.fault_reset()

    def status(self) -> dict[str, AxisStatus]:
        return {name: axis.status() for name, axis in self.axes.items()}

    def close(self) -> None:
        self.silent.set()
        if self.heartbeat is not None:
            self.heartbeat.join(timeout=1.0)
            self.heartbeat = None
        if self.connected:
            self.connected = False
            self.network.disconnect()
