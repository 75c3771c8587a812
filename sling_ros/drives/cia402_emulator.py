"""Emulated CiA-402 drives, on the plant of `emulator.EmulatedPlant`.

Each drive is a python-canopen LocalNode with the rig's EDS (its SDO server is
python-canopen's); this module adds what a LocalNode lacks: the CiA-402 state
machine, the NMT reset with its boot-up, the SYNC consumer, the RPDOs copied
into the drive, the TPDOs filled and sent, the heartbeat consumer (0x1016) with
the communication-loss action (0x6007), EMCY. On each SYNC the plant advances
one control period with the commands the drives applied since the last, and the
drives sample it (an idealisation: a late SYNC does not leave the rig longer on
the command in force, as on a real rig it would; msg_docs/drives.md); without
SYNC (bus silence, a dead master) the drives keep their own cycle, so the
physics never stops. The stand lets the rig go once the first RPDO has come:
the step at the next SYNC covers the period since the SYNC whose sample that
command answers, under the targets in force (zero), and the command acts from
that SYNC on, a period late as every later one. Imperfections beyond the
plant's sensors: the protocol's torque quantum (per mille of rated torque), a
transport delay of the TPDOs.
"""
from __future__ import annotations

import struct
import threading
import time

import canopen

from ..core.config import Mission
from .cia402 import (CONTROLWORD, ENABLED, FAULT, MODE_CST, MODE_CSV, MODE_DISPLAY, POSITION,
                     QUICK_STOP_ACTIVE, READY, STATUSWORD, STATUSWORDS, SWITCH_ON_DISABLED,
                     SWITCHED_ON, TARGET, TORQUE, VELOCITY)
from .emulator import EmulatedPlant
from .rig import AXES, HUB, TETHER_ANGLE, WINCH, Rig
from .scaling import to_int32

EMCY_HEARTBEAT = 0x8130  # CiA-301: life guard or heartbeat error
EMCY_GENERIC = 0x1000
FREE_RUN_AFTER = 2.0  # control periods without SYNC after which a drive cycles by itself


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


class EmulatedCia402Rig(EmulatedPlant):
    """The rig's CiA-402 drives on one CAN channel, backed by the mission's plant."""

    def __init__(self, rig: Rig, mission: Mission, channel: str | None = None):
        super().__init__(rig, mission)
        self.network = canopen.Network()
        self.network.connect(interface="virtual", channel=channel or rig.bus["channel"],
                             receive_own_messages=False)
        self.can_bus = self.network.bus
        self.drives = {name: EmulatedDrive(self.network, name, rig) for name in AXES}
        self.network.subscribe(0x80, self._on_sync)
        self.syncs = self.free_steps = 0
        self.running = True
        self.thread = threading.Thread(target=self._own_cycle, name="drive-cycle", daemon=True)
        self.thread.start()
        for drive in self.drives.values():  # power-on: boot-up, then PRE-OPERATIONAL
            drive.node.nmt.send_command(0x81)
            drive.node.nmt.send_command(0x80)

    def fault(self, axis: str, code: int | None = None) -> None:
        with self.lock:
            self.drives[axis].fault(EMCY_GENERIC if code is None else code)

    def silence(self) -> None:
        with self.lock:
            self.silent = True
            for drive in self.drives.values():
                drive.node.nmt.stop_heartbeat()
                self.network.unsubscribe(0x700 + drive.master_id, drive._on_master_heartbeat)
                self.network.unsubscribe(drive.node.sdo.rx_cobid, drive.node.sdo.on_request)

    def drive_states(self) -> dict[str, str]:
        return {name: drive.state for name, drive in self.drives.items()}

    def counters(self) -> dict:
        return {"syncs": self.syncs, "free_steps": self.free_steps,
                "master_heartbeat_gap": max(d.master_gap for d in self.drives.values())}

    def applied(self) -> tuple[float, float]:
        hub, winch, s = self.drives[HUB], self.drives[WINCH], self.plant.state
        winch_rate = 0.0  # disabled, quick stop or fault: the brake holds the drum
        if winch.state == ENABLED and winch.mode == MODE_CSV:
            winch_rate = self.scale.length_rate(winch.target)
        torque = 0.0  # disabled or fault: the hub coasts
        if hub.state == ENABLED and hub.mode == MODE_CST:
            torque = self.scale.hub_torque(hub.target)
        elif hub.state == QUICK_STOP_ACTIVE:  # the quick-stop ramp of the hub's rate
            decel = self.rig.hub.quick_stop_decel
            if abs(s.theta_dot) <= decel * self.dt and hub.od(0x605A) in (1, 2):
                hub.state = SWITCH_ON_DISABLED
            else:
                torque = self.scale.hub_torque(self.scale.hub_torque_command(
                    self.torque_reaching(self.ramped(decel), winch_rate)))
        return torque, winch_rate

    def _on_sync(self, can_id, data, timestamp):
        with self.lock:
            if self.silent:
                return
            self.syncs += 1
            self._release_stand()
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
                self._release_stand()
                if self.moving and now - self.last_step > FREE_RUN_AFTER * self.dt:
                    self.step()
                    self.free_steps += 1

    def _release_stand(self) -> None:
        """The stand lets go once a command has come, or once a drive acts by itself (a
        quick stop before any command ramps the hub)."""
        if any(d.commanded or d.state == QUICK_STOP_ACTIVE for d in self.drives.values()):
            self.release()

    def _tpdos(self) -> list:
        frames = []
        angle, tension = self.rig.tether_angle, self.rig.tension
        for name, drive in self.drives.items():
            if not drive.operational:
                continue
            position, velocity = self.encoder(name)
            torque = self.scale.hub_torque_command(self.torque) if name == HUB else 0
            values = {STATUSWORD: STATUSWORDS[drive.state], MODE_DISPLAY: drive.mode,
                      TORQUE: torque, POSITION: to_int32(position), VELOCITY: round(velocity)}
            if angle["drive"] == name:
                position, velocity = self.encoder(TETHER_ANGLE)
                values[angle["position_object"]] = position
                values[angle["velocity_object"]] = round(velocity)
            if tension["drive"] == name:
                values[tension["object"]] = self.scale.tension_counts(self.tension())
            for pdo_map in drive.node.tpdo.values():
                if pdo_map.enabled and pdo_map.map:
                    for var in pdo_map.map:
                        var.raw = values.get(var.index, 0)
                    frames.append(pdo_map)
        return frames

    def close(self) -> None:
        self.running = False
        self.thread.join(timeout=1.0)
        for drive in self.drives.values():
            drive.node.nmt.stop_heartbeat()
        self.network.disconnect()
