"""Message <-> core conversions: the only place that knows the JointState layout.

The decoders read any message with the contract's fields (rclpy's messages, or
the ones rosbags deserializes from a bag), its joints in any order and others
beside them (joint_state_broadcaster's /joint_states). A command may carry one
entry per joint in each array (ours: NaN where not commanded) or be packed per
interface, as topic_based_ros2_control sends it: an array lists only the joints
with that command interface, and in the sling only the hub has effort and only
the reel velocity."""
from __future__ import annotations

import math
import time

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState

from ..core.dynamics import SlingState
from ..core.plant import Measurement
from ..core.supervision import TELEMETRY, Sample
from ..core.timebase import nanoseconds
from . import names


class MessageError(ValueError):
    """A message does not carry what the contract says it must."""


def stamp(t: float) -> Time:
    return _time(nanoseconds(t))


def stamp_ns(msg_stamp: Time) -> int:
    return msg_stamp.sec * 1_000_000_000 + msg_stamp.nanosec


def received_at(info: dict) -> float:
    """When the middleware received a message, on time.monotonic()'s clock: its
    receive stamp (rmw message info, the system clock in ns) moved back by how long
    ago that was. A reader's own delay in taking the message is then not counted as
    the sender's."""
    return time.monotonic() - max(0.0, (time.time_ns() - info["received_timestamp"]) / 1e9)


def state_message(t: float, m: Measurement) -> JointState:
    return _state(stamp(t), m.state, m.torque, m.tension)


def sample_message(sample: Sample) -> JointState:
    """A measured sample as the state message it came in (its stamp exact)."""
    return _state(_time(sample.stamp_ns), sample.state, sample.torque, sample.tension)


def _time(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _state(at: Time, s: SlingState, torque: float, tension: float) -> JointState:
    msg = JointState()
    msg.header.stamp = at
    msg.name = list(names.STATE_JOINTS)
    msg.position = [s.theta, s.length, s.phi]
    msg.velocity = [s.theta_dot, s.length_rate, s.phi_dot]
    msg.effort = [torque, tension, 0.0]
    return msg


def _index(msg, joints: tuple[str, ...], what: str) -> list[int]:
    try:
        return [list(msg.name).index(j) for j in joints]
    except ValueError:
        raise MessageError(f"{what} names {list(msg.name)}: must include {list(joints)}") from None


def state_from_message(msg) -> Sample:
    """The sample a state message carries, its time on the plant's clock (stamp / 1e9,
    exactly as `core.timebase.sample_time` rounds it); raises MessageError on a bad
    message."""
    i_hub, i_reel, i_swing = _index(msg, names.STATE_JOINTS, "state")
    try:
        pos, vel, eff = msg.position, msg.velocity, msg.effort
        state = SlingState(pos[i_hub], vel[i_hub], pos[i_swing], vel[i_swing], pos[i_reel],
                           vel[i_reel])
        torque, tension = eff[i_hub], eff[i_reel]
    except IndexError:
        raise MessageError("state: position, velocity and effort need one entry per joint") from None
    bad = [f for f, v in zip(SlingState._fields, state) if not math.isfinite(v)]
    bad += [what for what, v in (("torque (hub effort)", torque),
                                 ("tension (tether_reel effort)", tension)) if not math.isfinite(v)]
    if bad:
        raise MessageError(f"state has non-finite {', '.join(bad)}")
    if not state.length > 0.0:
        raise MessageError(f"state has tether length {state.length!r} m: must be > 0")
    ns = stamp_ns(msg.header.stamp)
    return Sample(ns, ns / 1e9, state, torque, tension)


def command_message(stamp_of_state: Time, torque: float, winch_rate: float) -> JointState:
    """Commands answer a state: the header stamp is that state's stamp."""
    msg = JointState()
    msg.header.stamp = stamp_of_state
    msg.name = list(names.COMMAND_JOINTS)
    msg.velocity = [math.nan, winch_rate]  # NaN: not commanded
    msg.effort = [torque, math.nan]
    return msg


def command_from_message(msg) -> tuple[int, float, float]:
    """(stamp ns, hub torque, winch rate); finiteness is the plant's to judge."""
    i_hub, i_reel = _index(msg, names.COMMAND_JOINTS, "command")
    torque = _commanded(msg, "effort", names.HUB, i_hub)
    rate = _commanded(msg, "velocity", names.REEL, i_reel)
    return stamp_ns(msg.header.stamp), torque, rate


def _commanded(msg, interface: str, joint: str, i: int) -> float:
    """The value of `joint`'s command `interface`: one entry per joint, or the only
    entry of an array packed per interface."""
    values = getattr(msg, interface)
    if len(values) == len(msg.name):
        return values[i]
    if len(values) == 1:
        return values[0]
    raise MessageError(f"command: {interface} has {len(values)} entries for {len(msg.name)} "
                       f"joints: one per joint, or only {joint}'s (packed per interface)")


def telemetry_message(stamp_of_state: int, values) -> JointState:
    """/sling/telemetry: a JointState used as a named vector, one entry per field of
    `core.supervision.TELEMETRY` (name, position = the value), stamped as the state
    it is derived from: PlotJuggler plots each by its name, Foxglove by its index."""
    msg = JointState()
    msg.header.stamp = _time(stamp_of_state)
    msg.name = list(TELEMETRY)
    msg.position = [float(v) for v in values]
    return msg


def telemetry_from_message(msg) -> tuple[int, dict[str, float]]:
    """(stamp ns, {field: value}) of a telemetry message; fields it lacks are NaN."""
    got = dict(zip(msg.name, msg.position))
    return stamp_ns(msg.header.stamp), {k: float(got.get(k, math.nan)) for k in TELEMETRY}


def status(name: str, level: bytes, message: str, values: dict) -> DiagnosticStatus:
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id="sling",
                            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
