"""Emulated drives backed by the core's plant: a rig on a CAN bus, without hardware.

`EmulatedPlant` is what every backend's emulator shares: the mission's plant,
advanced one control period at a time with what the drives apply; its sensors
with the rig file's imperfections (encoder counts, the load cell's noise, bias
and sample rate); faults injected as they happen to a rig (`fault`, `silence`,
`freeze`). The rig powers on in the mission's initial state and is held there,
as by a test stand, until the drives are first commanded: a mission's initial
state need not be a state of rest. The mission's clock starts at the sample the
first command answers, so the rig's time starts there too (`release`): it moves
from that sample on under the targets in force until the command acts. Held a
period longer, the rig would run a period behind the stamps it is measured by,
and the tabletop's length schedule ahead of it: offline, its tether angle then
passes pi/2 by 0.07 rad per period held. Each backend's module adds its protocol
(cia402_emulator: CiA-402 drives on SYNC; odrive_emulator: ODrive axes on their
own clock).

Where the taut-tether equations have no state left (a tether reeled in to the hub,
where the angle equation is singular) the rig carries on as one whose tether was
cut (`core.plant.Plant.cut`): the hub alone under its drive, the reel at the
winch's rate, the load cell unloaded; the drives' protocols go on. Reeled in on by
the taut equations, a 5 mm lab tether reached NaN within half a second, and the NaN
reading stopped the emulator's cycle with its watchdogs. A slack tether, or one
wrapping past 91 deg, where an offline run stops, is integrated on, as by the
simulator node: the stack judges the load cell and the angle (an emulated lab
deployment on a loaded host passes 91.3 deg and dips slack for a sample). Cutting
there read a brief dip as a tether slack for good and tripped lab runs at the start.
The state log names the first model end (`slack`) and the cut (`cut`).
"""
from __future__ import annotations

import math
import random
import threading
import time

from ..core.config import Mission
from ..core.controller import HubRateControl
from ..core.phases import prepare
from ..core.simulate import warm_up
from .drive import error_frame, ramped_down
from .rig import CIA402, HUB, TETHER_ANGLE, WINCH, Rig
from .scaling import Scaling

ENCODERS = (HUB, WINCH, TETHER_ANGLE)


class EmulatedPlant:
    """The plant behind a rig's emulated drives, and its sensors."""

    def __init__(self, rig: Rig, mission: Mission):
        self.rig, self.mission = rig, mission
        self.dt = mission.control_period
        setup = prepare(mission)
        warm_up(setup)  # compiled now, not in the first cycle (it would stall every thread)
        self.plant = setup.plant()
        self.rates = HubRateControl(setup)
        self.scale = Scaling(rig)
        self.length_at_zero = setup.initial.state.length  # the winch is homed there
        self.lock = threading.RLock()
        emulation = rig.emulation
        self.random = random.Random(emulation["seed"])
        self.cell_period = 1.0 / rig.tension["sample_rate"]
        self.cell_value, self.cell_sampled = 0.0, -math.inf
        self.time = 0.0  # plant time since power-on
        self.torque = 0.0  # hub torque applied over the last step (N m)
        self.frozen: dict[str, tuple] = {}  # encoder -> (position, velocity) it reports
        self.silent = False
        self.moving = False  # held in the initial state until the first command
        self.slack: str | None = None  # the model's end, described (core.plant.Slack)
        self.last_step = time.monotonic()

    # what the drives apply (each backend's)
    def applied(self) -> tuple[float, float]:
        """(hub torque N m, winch rate m/s) the drives apply over the next step."""
        raise NotImplementedError

    def drive_states(self) -> dict[str, str]:
        """Each axis's state as its protocol names it."""
        raise NotImplementedError

    def fault(self, axis: str, code: int | None = None) -> None:
        """The drive faults (its power stage off) and says so with `code`."""
        raise NotImplementedError

    def silence(self) -> None:
        """Bus silence, as a cut cable: the drives send and receive nothing."""
        raise NotImplementedError

    can_bus = None  # the CAN emulators' python-can bus

    def bus_error(self, kind: str) -> None:
        """The host's CAN controller reports `kind` (drive.BUS_FAULTS) in an error frame."""
        if self.can_bus is None:
            raise ValueError("a rig on ros2_control has no CAN bus")
        self.can_bus.send(error_frame(kind))

    def close(self) -> None:
        raise NotImplementedError

    # the physics
    def release(self) -> None:
        """The stand lets go, as of the rig's last sample (the one the first command
        answers, when the driver answered its latest): from then on the plant steps."""
        if not self.moving:
            self.moving = True
            self.last_step = time.monotonic()  # the free-running cycle counts from here

    def step(self) -> None:
        """One control period of the plant with what the drives apply."""
        torque, winch_rate = self.applied()
        applied = self.plant.step(self.dt, torque, winch_rate)
        self.torque = applied.torque
        end = self.plant.slack(self.time, self.dt)
        if end:
            self.slack = self.slack or end.describe()
            if end.reeled_in and not self.plant.severed:
                self.plant.cut()  # the stack sees an unloaded load cell
        self.time += self.dt
        self.last_step = time.monotonic()

    def torque_reaching(self, target_rate: float, winch_rate: float) -> float:
        """The torque a drive's rate loop applies to bring the hub to `target_rate`
        within a step (a quick-stop ramp, a velocity mode)."""
        if self.plant.severed:  # the hub alone
            gap = target_rate - self.plant.state.theta_dot
            return self.plant.params.hub_inertia * gap / self.dt
        return self.rates.torque_reaching(self.plant.state, winch_rate, target_rate)

    def ramped(self, decel: float) -> float:
        """The hub rate one quick-stop ramp step (decel, rad/s^2) on from now."""
        return ramped_down(self.plant.state.theta_dot, decel, self.dt)

    # the sensors
    def freeze(self, encoder: str) -> None:
        """The encoder (hub, winch or tether_angle) reports its last reading for good."""
        with self.lock:
            self.frozen[encoder] = self.encoder(encoder)

    def encoder(self, encoder: str) -> tuple[int, float]:
        """(position in counts, velocity in counts/s) of an encoder."""
        if encoder in self.frozen:
            return self.frozen[encoder]
        s, sc = self.plant.state, self.scale
        if encoder == HUB:
            return sc.hub_counts(s.theta), s.theta_dot / sc.rad_per_hub_count
        if encoder == WINCH:
            return (sc.winch_counts(s.length, self.length_at_zero),
                    s.length_rate / sc.m_per_winch_count)
        return sc.angle_counts(s.phi), s.phi_dot / sc.rad_per_angle_count

    def tension(self) -> float:
        """The load cell: sampled at its own rate, held in between (N)."""
        if self.time - self.cell_sampled >= self.cell_period - 1e-9:
            e = self.rig.emulation
            self.cell_value = (self.plant.measure().tension + e["load_cell_bias"]
                               + self.random.gauss(0.0, e["load_cell_noise"]))
            self.cell_sampled = self.time
        return self.cell_value

    def true_state(self) -> dict:
        """The plant's own state, with each drive's state (for tests, logs)."""
        with self.lock:
            return {"wall": time.monotonic(), "time": self.time, **self.plant.state._asdict(),
                    "tension": self.plant.measure().tension, "torque": self.torque,
                    "slack": self.slack, "cut": self.plant.severed,
                    **{f"{n}_state": state for n, state in self.drive_states().items()},
                    **self.counters()}

    def counters(self) -> dict:
        return {}


def emulator_for(rig: Rig, mission: Mission, channel: str | None = None) -> EmulatedPlant:
    """The rig's emulated drives, on python-can's virtual `channel` (default: the rig's)."""
    if rig.backend == CIA402:
        from .cia402_emulator import EmulatedCia402Rig
        return EmulatedCia402Rig(rig, mission, channel)
    from .odrive_emulator import EmulatedOdriveRig
    return EmulatedOdriveRig(rig, mission, channel)
