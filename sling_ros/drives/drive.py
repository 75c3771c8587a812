"""The drive layer's interface, without rclpy: what sling_drive_node needs of a
backend (CiA-402, ODrive CANSimple).

A backend drives the whole rig (hub, winch and their inputs) because its cycle
is the bus's: one SYNC samples every drive at once. Every call that waits has a
deadline from the rig file and raises DriveError naming the drive, what it
waited for and what it saw instead.
"""
from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import can

from ..core.dynamics import SlingState
from ..core.errors import SlingError


def ramped_down(rate: float, decel: float, dt: float) -> float:
    """A rate `dt` further along a quick-stop ramp of `decel` (per s, toward rest and
    no further): the hub's as the drives' quick stop brings it down."""
    return math.copysign(max(abs(rate) - decel * dt, 0.0), rate)


class DriveError(SlingError):
    """A drive did not do what it was asked within its deadline, or reported a fault."""


@dataclass(frozen=True)
class RigSample:
    """One cycle's measurement of the sling, in SI: the state, the hub torque being
    applied and the tension, stamped with the cycle's sample time (the SYNC's, on
    the driver's monotonic clock, s)."""

    time: float
    state: SlingState
    torque: float
    tension: float
    missing: tuple[str, ...] = ()  # drives whose feedback did not come this cycle


@dataclass
class AxisStatus:
    """What /diagnostics says of one drive."""

    state: str = "unknown"  # the CiA-402 state, or the ODrive axis state
    mode: int = 0  # the mode of operation the drive displays
    error_register: int = 0
    error_code: int = 0  # the last EMCY's code, or the axis error bits (0: none)
    emcy: list[str] = field(default_factory=list)  # the EMCY (or axis error) history, explained
    heartbeat_age: float = float("inf")  # s since the drive's last heartbeat
    nmt: str = "unknown"
    operating: bool = False  # applying the driver's commands (CiA-402: OPERATION ENABLED)
    faulted: bool = False


# SocketCAN's error frames (linux/can/error.h): the class bits in the frame's id
CAN_ERR_CRTL, CAN_ERR_BUSOFF, CAN_ERR_RESTARTED, CAN_ERR_CNT = 0x04, 0x40, 0x100, 0x200
# data[1] of a controller problem (CAN_ERR_CRTL)
CTRL_WARNING, CTRL_PASSIVE, CTRL_ACTIVE = 0x0C, 0x30, 0x40  # RX|TX warning, RX|TX passive
BUS_ACTIVE, BUS_WARNING, BUS_PASSIVE, BUS_OFF = "error active", "error warning", \
    "error passive", "bus off"


# What `sling emulate` injects as `bus KIND`: (class bits, data[1], the TX error counter)
BUS_FAULTS = {"warning": (CAN_ERR_CRTL | CAN_ERR_CNT, CTRL_WARNING, 96),
              "passive": (CAN_ERR_CRTL | CAN_ERR_CNT, CTRL_PASSIVE, 128),
              "off": (CAN_ERR_BUSOFF | CAN_ERR_CNT, 0, 255),
              "restarted": (CAN_ERR_RESTARTED | CAN_ERR_CNT, 0, 0)}


def error_frame(kind: str) -> can.Message:
    """An error frame of the host's controller as socketcan delivers it (BUS_FAULTS)."""
    bits, ctrl, tx_errors = BUS_FAULTS[kind]
    return can.Message(arbitration_id=bits, is_error_frame=True, is_extended_id=False,
                       data=bytes([0, ctrl, 0, 0, 0, 0, tx_errors, 0]))


class BusErrors:
    """The host's CAN controller as its error frames tell (socketcan delivers them to
    every socket; python-can's virtual and remote buses carry those an emulator
    sends): how many came, its error state and its last TX and RX error counters.
    A listener of the bus's Notifier."""

    def __init__(self):
        self.frames = 0
        self.state = BUS_ACTIVE
        self.tx_errors = self.rx_errors = 0

    def __call__(self, msg) -> None:
        if not msg.is_error_frame:
            return
        self.frames += 1
        kind, data = msg.arbitration_id, bytes(msg.data).ljust(8, b"\0")
        if kind & CAN_ERR_BUSOFF:
            self.state = BUS_OFF
        elif kind & CAN_ERR_RESTARTED:
            self.state = BUS_ACTIVE
        elif kind & CAN_ERR_CRTL:
            self.state = (BUS_PASSIVE if data[1] & CTRL_PASSIVE else BUS_WARNING
                          if data[1] & CTRL_WARNING else BUS_ACTIVE if data[1] & CTRL_ACTIVE
                          else self.state)
        if kind & CAN_ERR_CNT:
            self.tx_errors, self.rx_errors = data[6], data[7]

    def problem(self) -> str:
        """Why the drives must stop ('' if they need not): bus off, the controller
        sends nothing, so no setpoint reaches a drive."""
        return "CAN bus off: the host's CAN controller sends nothing" if self.state == BUS_OFF \
            else ""

    def values(self) -> dict[str, str | int]:
        return {"bus_state": self.state, "bus_error_frames": self.frames,
                "bus_tx_error_counter": self.tx_errors, "bus_rx_error_counter": self.rx_errors}


class Backend(ABC):
    """The rig's drives on one bus. Lifecycle: configure (bus open, drives found,
    PDOs and scaling set) -> activate (operational, enabled, cycling) -> deactivate
    (disabled) -> close."""

    command_delay_cycles: int  # the backend's rig.COMMAND_DELAY_CYCLES
    # True: the drives send their feedback on their own clock and `cycle` waits for
    # the next (ODrive, ros2_control), so the driver's cycle locks to it; False: the
    # driver's clock samples them (CiA-402's SYNC)
    paced_by_drives = False
    bus_errors: BusErrors | None = None  # a CAN backend's; None: not on a CAN bus

    @abstractmethod
    def configure(self) -> dict[str, dict]:
        """Open the bus, find each drive (its identity checked), map its PDOs and set
        its mode; return each drive's identity."""

    @abstractmethod
    def activate(self, length_at_zero: float, angle_at_zero: float) -> None:
        """Start the drives (NMT operational, heartbeats) and enable both axes; the
        winch position now is `length_at_zero`, the hub's `angle_at_zero`."""

    def await_whole_feedback(self, timeout: float, period: float) -> RigSample:
        """Cycle until one has every drive's feedback (a drive just enabled may miss the
        first): the sample where the positions' zero is."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                sample = self.cycle()
                if not sample.missing:
                    return sample
                problem = f"feedback missing from {', '.join(sample.missing)}"
            except DriveError as exc:
                problem = str(exc)
            if time.monotonic() > deadline:
                raise DriveError(f"no whole feedback within {timeout:g} s of enabling: {problem}")
            time.sleep(period)

    @abstractmethod
    def cycle(self) -> RigSample:
        """One control period: sample every drive (SYNC) and return the sample."""

    @abstractmethod
    def command(self, torque: float, winch_rate: float) -> None:
        """Set the hub torque (N m) and winch rate (m/s) the next cycle applies."""

    @abstractmethod
    def enable(self) -> None:
        """Both axes to OPERATION ENABLED (explicitly, with read-back)."""

    @abstractmethod
    def disable(self) -> None:
        """Both axes disabled: hub torque off, the winch braked."""

    @abstractmethod
    def quick_stop(self) -> None:
        """Each axis's own quick stop (hub: ramp down; winch: hold)."""

    @abstractmethod
    def fault_reset(self) -> None:
        """Clear faults into SWITCH ON DISABLED; nothing re-enables by itself."""

    @abstractmethod
    def status(self) -> dict[str, AxisStatus]:
        """Each drive's status, for /diagnostics."""

    @abstractmethod
    def close(self) -> None:
        """Stop the heartbeat and SYNC and close the bus (idempotent)."""
