"""Emulated CiA-402 drives backed by the core's plant: the rig on a CAN bus, without
hardware.

Each drive is a python-canopen LocalNode with the rig's EDS (its SDO server is
python-canopen's); this module adds what a LocalNode lacks: the CiA-402 state
machine, the NMT reset with its boot-up, the SYNC consumer, the RPDOs copied
into the drive, the TPDOs filled and sent, the heartbeat consumer (0x1016) with
the communication-loss action (0x6007), EMCY. On each SYNC the plant advances
one control period with the commands the drives applied since the last, and the
drives sample it; without SYNC (bus silence, a dead master) the drives keep
their own cycle, so the physics never stops. The rig powers on in the mission's
initial state and is held there, as by a test stand, until the first command
(RPDO) arrives: a mission's initial state need not be a state of rest. Imperfections from the rig file:
the protocol's torque quantum (per mille of rated torque), encoder counts, the
load cell's noise, bias and sample rate, a transport delay of the TPDOs. Faults
are injected with `fault`, `silence` and `freeze`.
"""
from __future__ import annotations

import math
import random
import struct
import threading
import time

import canopen

from ..core.config import Mission
from ..core.controller import HubRateControl
from ..core.phases import prepare
from ..core.plant import Plant
from ..core.simulate import warm_up
from .cia402 import (CONTROLWORD, ENABLED, FAULT, MODE_CST, MODE_CSV, MODE_DISPLAY, POSITION,
                     QUICK_STOP_ACTIVE, READY, STATUSWORD, STATUSWORDS, SWITCH_ON_DISABLED,
                     SWITCHED_ON, TARGET, TORQUE, VELOCITY)
from .rig import AXES, HUB, TETHER_ANGLE, WINCH, Rig
from .scaling import Scaling, to_int32

EMCY_HEARTBEAT = 0x8130  # CiA-301: life guard or heartbeat error
EMCY_GENERIC = 0x1000
FREE_RUN_AFTER = 2.0  # control periods without SYNC after which a drive cycles by itself
ENCODERS = (HUB, WINCH, TETHER_ANGLE)


class EmulatedDrive:
    """One CiA-402 drive: a LocalNode, its state machine, the targets it applies."""

    def __init__(self, network: canopen.Network, name: str, rig: Rig):
        self.name, self.axis = name, rig.axis(name)
        self.master_id = rig.bus["master_node_id"]
        self.node = canopen.LocalNode(self.axis.node_id, str(rig.eds_path))
        network.add_node(self.node)
        network.subscribe(0, self._on_nmt)
        self.network = network
        self.state = SWITCH_ON_DISABLED
        self.fault_code = 0
        self.target = 0  # the target the drive applies (drive units), latched at SYNC
        self.pending = 0  # the last one received
        self.controlword = 0
        self.last_master_heartbeat: float | None = None  # the consumer starts with the first
        self.master_gap = 0.0  # s, the longest between two master heartbeats seen
        self.lost = False  # the consumer fired: no more until the next heartbeat
        self.operational = False
        self.commanded = False  # an RPDO has come
        self.node.add_write_callback(self._on_write)
        self.node.add_read_callback(self._on_read)
        network.subscribe(0x700 + self.master_id, self._on_master_heartbeat)

    # the object dictionary
    def _on_read(self, index, subindex, od):
        if index == STATUSWORD:
            return STATUSWORDS[self.state]
        if index == MODE_DISPLAY:
            return self.od(0x6060)
        if index == 0x603F:
            return self.fault_code
        if index == 0x1001:
            return 1 if self.state == FAULT else 0
        return None

    def od(self, index: int, sub: int = 0) -> int:
        return self.node.sdo[index].raw if sub == 0 else self.node.sdo[index][sub].raw

    def _on_write(self, index, subindex, od, data):
        if index == CONTROLWORD:
            self.on_controlword(struct.unpack("<H", data)[0])
        elif index == TARGET[self.name]:
            self.pending = od.decode_raw(data)

    # the CiA-402 state machine (the controlword's commands, CiA-402 table 7)
    def on_controlword(self, cw: int) -> None:
        previous, self.controlword = self.controlword, cw
        s = self.state
        if s == FAULT:
            if cw & 0x80 and not previous & 0x80:
                self.state = SWITCH_ON_DISABLED
                self.fault_code = 0
                self.node.emcy.reset()
            return
        disable_voltage = cw & 0x02 == 0
        quick_stop = cw & 0x06 == 0x02
        if disable_voltage:
            self.state = SWITCH_ON_DISABLED
        elif quick_stop:
            self.state = QUICK_STOP_ACTIVE if s == ENABLED else (
                s if s == QUICK_STOP_ACTIVE else SWITCH_ON_DISABLED)
        elif cw & 0x87 == 0x06:  # shutdown
            if s in (SWITCH_ON_DISABLED, SWITCHED_ON, ENABLED):
                self.state = READY
        elif cw & 0x8F == 0x07:  # switch on / disable operation
            if s in (READY, ENABLED):
                self.state = SWITCHED_ON
        elif cw & 0x8F == 0x0F:  # enable operation
            if s in (READY, SWITCHED_ON):
                self.state = ENABLED
                self.target = self.pending = 0  # never a stale target on enabling
            elif s == QUICK_STOP_ACTIVE and 5 <= self.od(0x605A) <= 8:
                self.state = ENABLED

    def fault(self, code: int) -> None:
        self.state = FAULT
        self.fault_code = code
        self.node.emcy.send(code, register=0x01)

    # NMT, heartbeats
    def _on_nmt(self, can_id, data, timestamp):
        command, node_id = data[0], data[1]
        if node_id not in (0, self.axis.node_id):
            return
        if command in (0x81, 0x82):  # reset: as after power-on
            self.operational = False
            self.node.nmt.stop_heartbeat()
            self.node.data_store.clear()
            self.state, self.fault_code, self.controlword = SWITCH_ON_DISABLED, 0, 0
            self.last_master_heartbeat, self.lost, self.master_gap = None, False, 0.0
            self.node.nmt.send_command(0x81)  # boot-up
            self.node.nmt.send_command(0x80)  # PRE-OPERATIONAL
        elif command == 0x01:
            self.node.rpdo.read()
            self.node.tpdo.read()
            self.node.rpdo[1].add_callback(self._on_rpdo)
            self.operational = True
        elif command in (0x02, 0x80):
            self.operational = False

    def _on_rpdo(self, pdo_map) -> None:
        self.commanded = True
        for var in pdo_map.map:
            if var.index == TARGET[self.name]:
                self.pending = var.raw
        cw = pdo_map[CONTROLWORD].raw if CONTROLWORD in {v.index for v in pdo_map.map} else None
        if cw is not None and cw != self.controlword:
            self.on_controlword(cw)

    def _on_master_heartbeat(self, can_id, data, timestamp):
        now = time.monotonic()
        if self.last_master_heartbeat is not None:
            self.master_gap = max(self.master_gap, now - self.last_master_heartbeat)
        self.last_master_heartbeat, self.lost = now, False

    def watch_master(self, now: float) -> None:
        """The heartbeat consumer (0x1016:1 = master id << 16 | time in ms)."""
        consumer = self.od(0x1016, 1)
        timeout = (consumer & 0xFFFF) / 1000.0
        if not timeout or consumer >> 16 != self.master_id or self.lost \
                or self.last_master_heartbeat is None:
            return
        if now - self.last_master_heartbeat > timeout:
            self.lost = True
            self.node.emcy.send(EMCY_HEARTBEAT, register=0x10)
            action = self.od(0x6007)
            if action == 1:
                self.fault(EMCY_HEARTBEAT)
            elif action == 2:
                self.on_controlword(0x00)
            elif action == 3:
                self.on_controlword(0x02)

    def latch(self) -> None:
        """At SYNC: the target received since the last one is applied from now on."""
        self.target = self.pending

    @property
    def mode(self) -> int:
        return self.od(0x6060)


class EmulatedRig:
    """The rig's drives on one CAN channel, backed by the mission's plant."""

    def __init__(self, rig: Rig, mission: Mission, channel: str | None = None):
        self.rig, self.mission = rig, mission
        self.dt = mission.control_period
        setup = prepare(mission)
        warm_up(setup)  # compiled now, not in the first SYNC (it would stall every thread)
        self.plant = Plant(setup.params, setup.initial.state, setup.initial.input_energy)
        self.rates = HubRateControl(setup)
        self.scale = Scaling(rig)
        self.length_at_zero = setup.initial.state.length  # the winch is homed there
        self.lock = threading.RLock()
        self.network = canopen.Network()
        self.network.connect(interface="virtual", channel=channel or rig.bus["channel"],
                             receive_own_messages=False)
        self.drives = {name: EmulatedDrive(self.network, name, rig) for name in AXES}
        self.network.subscribe(0x80, self._on_sync)
        emulation = rig.emulation
        self.random = random.Random(emulation["seed"])
        self.cell_period = 1.0 / rig.tension["sample_rate"]
        self.cell_value, self.cell_sampled = 0.0, -math.inf
        self.time = 0.0  # plant time since power-on
        self.torque = 0.0  # hub torque applied over the last step (N m)
        self.frozen: dict[str, tuple] = {}  # encoder -> (position, velocity) it reports
        self.silent = False
        self.moving = False  # held in the initial state until the first command
        self.last_step = time.monotonic()
        self.syncs = self.free_steps = 0
        self.running = True
        self.thread = threading.Thread(target=self._own_cycle, name="drive-cycle", daemon=True)
        self.thread.start()
        for drive in self.drives.values():  # power-on: boot-up, then PRE-OPERATIONAL
            drive.node.nmt.send_command(0x81)
            drive.node.nmt.send_command(0x80)

    # faults, injected as they happen to a rig
    def fault(self, axis: str, code: int = EMCY_GENERIC) -> None:
        """The drive faults (its power stage off) and sends EMCY `code`."""
        with self.lock:
            self.drives[axis].fault(code)

    def silence(self) -> None:
        """Bus silence, as a cut cable: the drives send and receive nothing."""
        with self.lock:
            self.silent = True
            for drive in self.drives.values():
                drive.node.nmt.stop_heartbeat()
                self.network.unsubscribe(0x700 + drive.master_id, drive._on_master_heartbeat)
                self.network.unsubscribe(drive.node.sdo.rx_cobid, drive.node.sdo.on_request)

    def freeze(self, encoder: str) -> None:
        """The encoder (hub, winch or tether_angle) reports its last reading for good."""
        with self.lock:
            self.frozen[encoder] = self._encoder(encoder)

    # the physics
    def _commands(self) -> tuple[float, float]:
        hub, winch, s = self.drives[HUB], self.drives[WINCH], self.plant.state
        winch_rate = 0.0  # disabled, quick stop or fault: the brake holds the drum
        if winch.state == ENABLED and winch.mode == MODE_CSV:
            winch_rate = self.scale.length_rate(winch.target)
        torque = 0.0  # disabled or fault: the hub coasts
        if hub.state == ENABLED and hub.mode == MODE_CST:
            torque = self.scale.hub_torque(hub.target)
        elif hub.state == QUICK_STOP_ACTIVE:  # the quick-stop ramp of the hub's rate
            step = self.rig.hub.quick_stop_decel * self.dt
            if abs(s.theta_dot) <= step and hub.od(0x605A) in (1, 2):
                hub.state = SWITCH_ON_DISABLED
            else:
                target = math.copysign(max(abs(s.theta_dot) - step, 0.0), s.theta_dot)
                torque = self.scale.hub_torque(self.scale.hub_torque_command(
                    self.rates.torque_reaching(s, winch_rate, target)))
        return torque, winch_rate

    def step(self) -> None:
        """One control period of the plant with what the drives apply."""
        torque, winch_rate = self._commands()
        applied = self.plant.step(self.dt, torque, winch_rate)
        self.torque = applied.torque
        self.time += self.dt
        self.last_step = time.monotonic()

    def _on_sync(self, can_id, data, timestamp):
        with self.lock:
            if self.silent:
                return
            self.syncs += 1
            self.moving = self.moving or any(d.commanded for d in self.drives.values())
            if self.moving:
                self.step()
            frames = self._tpdos()
            for drive in self.drives.values():
                drive.latch()
        delay = self.rig.emulation["transport_delay"]
        if delay > 0:
            threading.Timer(delay, self._send, (frames,)).start()
        else:
            self._send(frames)

    def _send(self, frames) -> None:
        for pdo_map in frames:
            pdo_map.transmit()

    def _own_cycle(self) -> None:
        """The drives' own cycle: the heartbeat consumer, and the physics when no SYNC
        comes (the rig moves on whether or not the master talks to it)."""
        while self.running:
            time.sleep(self.dt / 2)
            with self.lock:
                now = time.monotonic()
                for drive in self.drives.values():
                    drive.watch_master(now)
                if self.moving and now - self.last_step > FREE_RUN_AFTER * self.dt:
                    self.step()
                    self.free_steps += 1

    # the sensors
    def _encoder(self, encoder: str) -> tuple[int, int]:
        s, sc = self.plant.state, self.scale
        if encoder in self.frozen:
            return self.frozen[encoder]
        if encoder == HUB:
            return sc.hub_counts(s.theta), round(s.theta_dot / sc.rad_per_hub_count)
        if encoder == WINCH:
            return (sc.winch_counts(s.length, self.length_at_zero),
                    round(s.length_rate / sc.m_per_winch_count))
        return sc.angle_counts(s.phi), round(s.phi_dot / sc.rad_per_angle_count)

    def _tension(self) -> float:
        """The load cell: sampled at its own rate, held in between."""
        if self.time - self.cell_sampled >= self.cell_period - 1e-9:
            e = self.rig.emulation
            self.cell_value = (self.plant.measure().tension + e["load_cell_bias"]
                               + self.random.gauss(0.0, e["load_cell_noise"]))
            self.cell_sampled = self.time
        return self.cell_value

    def _tpdos(self) -> list:
        frames = []
        angle, tension = self.rig.tether_angle, self.rig.tension
        for name, drive in self.drives.items():
            if not drive.operational:
                continue
            position, velocity = self._encoder(name)
            torque = self.scale.hub_torque_command(self.torque) if name == HUB else 0
            values = {STATUSWORD: STATUSWORDS[drive.state], MODE_DISPLAY: drive.mode,
                      TORQUE: torque, POSITION: to_int32(position), VELOCITY: velocity}
            if angle["drive"] == name:
                values[angle["position_object"]], values[angle["velocity_object"]] = \
                    self._encoder(TETHER_ANGLE)
            if tension["drive"] == name:
                values[tension["object"]] = self.scale.tension_counts(self._tension())
            for pdo_map in drive.node.tpdo.values():
                if pdo_map.enabled and pdo_map.map:
                    for var in pdo_map.map:
                        var.raw = values.get(var.index, 0)
                    frames.append(pdo_map)
        return frames

    def true_state(self) -> dict:
        """The plant's own state, with each drive's CiA-402 state (for tests, logs)."""
        with self.lock:
            s = self.plant.state
            return {"wall": time.monotonic(), "time": self.time, **s._asdict(), "tension": self.plant.measure().tension,
                    "torque": self.torque, "syncs": self.syncs, "free_steps": self.free_steps,
                    "master_heartbeat_gap": max(d.master_gap for d in self.drives.values()),
                    **{f"{n}_state": d.state for n, d in self.drives.items()}}

    def close(self) -> None:
        self.running = False
        self.thread.join(timeout=1.0)
        for drive in self.drives.values():
            drive.node.nmt.stop_heartbeat()
        self.network.disconnect()
