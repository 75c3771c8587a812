"""Emulated ODrive axes (CANSimple, firmware 0.6), on the plant of
`emulator.EmulatedPlant`.

Each node answers CANSimple frames as the firmware does for what the driver uses:
Get_Version, Set_Axis_State, Set_Controller_Mode, Set_Input_Torque and
Set_Input_Vel (the setpoints that feed the watchdog), Get_Torques and
Get_Encoder_Estimates on request, Clear_Errors, Estop, and RxSdo reads and writes
of the settings the rig file names by endpoint id (an unknown id is not answered).
An ODrive has no SYNC: the plant advances one control period at a time on the
emulator's own clock, and the nodes send their heartbeats and encoder estimates
at the rates set over RxSdo; the load cell, a node of its own, sends each sample
at its sample rate. On a watchdog expiry the axis goes IDLE with
WATCHDOG_TIMER_EXPIRED. An idle winch is held by its brake once the driver has
configured the brake's GPIO; without a brake it coasts, and the rigid-tether plant
carries a coasting reel only as one keeping its last rate (payout under tension is
worse). An idle hub coasts. The stand releases the rig at the first setpoint asking
for motion (non-zero): the driver sends zero setpoints before the mission starts.
The next step applies it: an axis applies a setpoint as it comes.
"""
from __future__ import annotations

import struct
import threading
import time

import can

from ..core.config import Mission
from .emulator import EmulatedPlant
from .odrive import (AXIS_STATES, CLEAR_ERRORS, CLOSED_LOOP, DRV_FAULT, ENCODER_ESTIMATES,
                     ENDPOINT_TYPES, ESTOP, GET_TORQUES, GET_VERSION, HEARTBEAT, IDLE, RX_SDO,
                     SDO_READ, SDO_WRITE, SET_AXIS_STATE, SET_CONTROLLER_MODE, SET_INPUT_TORQUE,
                     SET_INPUT_VEL, TORQUE_CONTROL, TX_SDO, VELOCITY_CONTROL,
                     WATCHDOG_TIMER_EXPIRED, can_id)
from .rig import HUB, TETHER_ANGLE, WINCH, Rig
from .scaling import to_int32

ESTOP_REQUESTED = 0x02000000
HARDWARE = (6, 2, 0)  # the hardware version Get_Version reports (major, minor, variant)
DEFAULT_RATES_MS = {"heartbeat_msg_rate_ms": 100, "encoder_msg_rate_ms": 10}


class EmulatedAxis:
    """One ODrive axis (or a node with only its encoder): its state, controller mode,
    setpoints, error bits and settings."""

    def __init__(self, name: str, node_id: int):
        self.name, self.node_id = name, node_id
        self.state, self.error = IDLE, 0
        self.input_torque = self.input_vel = 0.0
        self.settings = {"enable_watchdog": False, "watchdog_timeout": 0.0,
                         "brake_gpio_num": None, "control_mode": VELOCITY_CONTROL,
                         "input_mode": 2, **DEFAULT_RATES_MS}
        self.last_fed = time.monotonic()
        self.due = {"heartbeat_msg_rate_ms": 0.0, "encoder_msg_rate_ms": 0.0}

    @property
    def control_mode(self) -> int:
        return self.settings["control_mode"]

    def idle(self, error: int = 0) -> None:
        self.state, self.error = IDLE, self.error | error

    def watch(self, now: float) -> None:
        """The watchdog: fed by setpoints; on expiry the axis goes IDLE."""
        if self.state == CLOSED_LOOP and self.settings["enable_watchdog"] and \
                now - self.last_fed > self.settings["watchdog_timeout"]:
            self.idle(WATCHDOG_TIMER_EXPIRED)


class EmulatedOdriveRig(EmulatedPlant):
    """The rig's ODrive axes, its tether-angle encoder node and load cell on one CAN
    channel, backed by the mission's plant."""

    def __init__(self, rig: Rig, mission: Mission, channel: str | None = None):
        super().__init__(rig, mission)
        self.axes = {HUB: EmulatedAxis(HUB, rig.hub.node_id),
                     WINCH: EmulatedAxis(WINCH, rig.winch.node_id),
                     TETHER_ANGLE: EmulatedAxis(TETHER_ANGLE, rig.tether_angle["node_id"])}
        self.by_id = {a.node_id: a for a in self.axes.values()}
        self.endpoints = {rig.odrive[key]: key for key in ENDPOINT_TYPES}
        self.firmware = tuple(int(x) for x in rig.odrive["firmware"].split("."))
        self.winch_rate = 0.0  # what the reel did over the last step (a coasting reel keeps it)
        self.cell_due = 0.0
        self.send_lock = threading.Lock()
        self.bus = can.Bus(interface="virtual", channel=channel or rig.bus["channel"],
                           receive_own_messages=False)
        self.notifier = can.Notifier(self.bus, [self._on_message])
        self.can_bus = self.bus
        self.running = True
        self.thread = threading.Thread(target=self._own_cycle, name="odrive-cycle", daemon=True)
        self.thread.start()

    # faults
    def fault(self, axis: str, code: int | None = None) -> None:
        with self.lock:
            self.axes[axis].idle(DRV_FAULT if code is None else code)

    def silence(self) -> None:
        with self.lock:
            self.silent = True

    def drive_states(self) -> dict[str, str]:
        return {name: AXIS_STATES[self.axes[name].state] for name in (HUB, WINCH)}

    def counters(self) -> dict:
        return {"hub_error": self.axes[HUB].error, "winch_error": self.axes[WINCH].error,
                "winch_braked": self._braked()}

    # what the axes apply
    def _braked(self) -> bool:
        winch = self.axes[WINCH]
        return winch.state != CLOSED_LOOP and winch.settings["brake_gpio_num"] is not None

    def applied(self) -> tuple[float, float]:
        hub, winch, sc = self.axes[HUB], self.axes[WINCH], self.scale
        if winch.state == CLOSED_LOOP and winch.control_mode == VELOCITY_CONTROL:
            self.winch_rate = winch.input_vel * sc.m_per_winch_turn
        elif self._braked():
            self.winch_rate = 0.0
        torque = 0.0  # idle: the hub coasts
        if hub.state == CLOSED_LOOP:
            if hub.control_mode == TORQUE_CONTROL:
                torque = sc.hub_torque_of_motor(hub.input_torque)
            elif hub.control_mode == VELOCITY_CONTROL:
                torque = self.torque_reaching(hub.input_vel * sc.rad_per_hub_turn, self.winch_rate)
        return torque, self.winch_rate

    # the frames
    def _send(self, axis: EmulatedAxis, command: int, data: bytes, delay: float = 0.0) -> None:
        msg = can.Message(arbitration_id=can_id(axis.node_id, command), data=data,
                          is_extended_id=False)
        if delay > 0:
            threading.Timer(delay, self._put, (msg,)).start()
        else:
            self._put(msg)

    def _put(self, msg: can.Message) -> None:
        if self.silent:
            return
        with self.send_lock:
            try:
                self.bus.send(msg)
            except can.CanError:  # the bus is closing
                pass

    def _estimates(self, axis: EmulatedAxis) -> bytes:
        counts, velocity = self.encoder(axis.name)
        cpr = (self.rig.tether_angle["counts_per_rev"] if axis.name == TETHER_ANGLE
               else self.rig.axis(axis.name).counts_per_rev)
        return struct.pack("<ff", counts / cpr, velocity / cpr)

    def _on_message(self, msg: can.Message) -> None:
        axis = self.by_id.get(msg.arbitration_id >> 5)
        if axis is None or msg.is_error_frame:
            return
        command, data, now = msg.arbitration_id & 0x1F, bytes(msg.data), time.monotonic()
        with self.lock:
            if self.silent:
                return
            if msg.is_remote_frame:
                answer = self._answer(axis, command)
                if answer is not None:
                    self._send(axis, command, answer)
                return
            if command == SET_AXIS_STATE and len(data) >= 4:
                state = struct.unpack_from("<I", data)[0]
                if state == CLOSED_LOOP and not axis.error and axis.name != TETHER_ANGLE:
                    axis.state, axis.last_fed = CLOSED_LOOP, now
                elif state == IDLE:
                    axis.idle()
            elif command == SET_CONTROLLER_MODE and len(data) == 8:
                axis.settings["control_mode"], axis.settings["input_mode"] = \
                    struct.unpack("<II", data)
            elif command == SET_INPUT_TORQUE and len(data) >= 4:
                axis.input_torque, axis.last_fed = struct.unpack_from("<f", data)[0], now
                if axis.input_torque != 0.0:
                    self.release()
            elif command == SET_INPUT_VEL and len(data) == 8:
                axis.input_vel, axis.last_fed = struct.unpack_from("<f", data)[0], now
                if axis.input_vel != 0.0:
                    self.release()
            elif command == CLEAR_ERRORS:
                axis.error = 0
            elif command == ESTOP:
                axis.idle(ESTOP_REQUESTED)
            elif command == RX_SDO and len(data) >= 4:
                self._sdo(axis, data)

    def _answer(self, axis: EmulatedAxis, command: int) -> bytes | None:
        if command == GET_VERSION:
            return bytes([2, *HARDWARE, *self.firmware, 0])
        if command == ENCODER_ESTIMATES:
            return self._estimates(axis)
        if command == GET_TORQUES and axis.name == HUB:
            return struct.pack("<ff", axis.input_torque, self.torque / self.scale.hub_gear)
        return None

    def _sdo(self, axis: EmulatedAxis, data: bytes) -> None:
        opcode, endpoint = struct.unpack_from("<BH", data)
        key = self.endpoints.get(endpoint)
        if key is None:
            return  # not an endpoint of this firmware: no answer
        fmt = "<" + ENDPOINT_TYPES[key]
        if opcode == SDO_WRITE and len(data) >= 4 + struct.calcsize(fmt):
            axis.settings[key] = struct.unpack_from(fmt, data, 4)[0]
        elif opcode == SDO_READ:
            value = axis.settings[key]
            self._send(axis, TX_SDO, struct.pack("<BHB", 0, endpoint, 0)
                       + struct.pack(fmt, 0 if value is None else value))

    # the emulator's own clock
    def _own_cycle(self) -> None:
        """Every control period: the watchdogs, one step of the plant (once released),
        the cyclic frames that are due."""
        due = time.monotonic()
        while self.running:
            due += self.dt
            time.sleep(max(0.0, due - time.monotonic()))
            with self.lock:
                now = time.monotonic()
                for axis in self.axes.values():
                    axis.watch(now)
                if self.moving:
                    self.step()
                if self.silent:
                    continue
                delay = self.rig.emulation["transport_delay"]
                for axis in self.axes.values():
                    for key, command in (("heartbeat_msg_rate_ms", HEARTBEAT),
                                         ("encoder_msg_rate_ms", ENCODER_ESTIMATES)):
                        period = axis.settings[key] / 1000.0
                        if period > 0 and now >= axis.due[key] - 1e-4:
                            axis.due[key] = max(axis.due[key] + period, now)
                            data = (struct.pack("<IBBBB", axis.error, axis.state, 0, 0, 0)
                                    if command == HEARTBEAT else self._estimates(axis))
                            self._send(axis, command, data, delay)
                if now >= self.cell_due - 1e-4:
                    self.cell_due = max(self.cell_due + self.cell_period, now)
                    self._put(can.Message(
                        arbitration_id=self.rig.tension["can_id"], is_extended_id=False,
                        data=struct.pack("<i", to_int32(self.scale.tension_counts(self.tension())))))

    def close(self) -> None:
        self.running = False
        self.thread.join(timeout=1.0)
        self.notifier.stop(timeout=1.0)
        self.bus.shutdown()
