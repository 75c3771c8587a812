"""sling_supervisor_node: watches the measured state, independently of the
controller. Tracks the mission phase (and flags disagreement with the
controller's), filters the tension against a warning and a trip threshold with
a latched trip that holds or aborts until reset, publishes /diagnostics
(OK / WARN / ERROR, STALE when state stops) and, at the end, the mission summary.
Its account begins with the state the controller's first command answers.
"""
from __future__ import annotations

import json
import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from sling_ros.core.phases import PhaseSequence, prepare
from sling_ros.core.summary import jsonable
from sling_ros.core.supervision import MeasuredRun, MissionStart, TensionLimits, TensionMonitor
from sling_ros.core.vocabulary import (ABORTED, COMPLETE, MODE_ABORT, MODE_HOLD, MODE_RUN,
                                       OUTCOME_ABORTED, OUTCOME_COMPLETE, OUTCOME_TRIPPED,
                                       PROTECTION_TRIP, PROTECTION_WARN, WAITING)
from sling_ros.nodes import SUPERVISOR
from sling_ros.ros import convert, names, qos
from sling_ros.ros.params import declare_checked, declare_mission
from sling_ros.ros.runner import run_node

SPEC = SUPERVISOR
DIAGNOSTICS_PERIOD = 0.5  # s wall
STATES_BEFORE_START = 1000  # kept until the first command says which one the mission starts at


class SupervisorNode(Node):
    def __init__(self):
        super().__init__(SPEC.name)
        self.mission = declare_mission(self)
        self.opts = declare_checked(self, SPEC.params)
        self.setup = prepare(self.mission)
        self.tracker = PhaseSequence(self.setup)  # the mission's phases, on measured states
        self.monitor = TensionMonitor(TensionLimits(self.opts["tension_warn"],
                                                    self.opts["tension_trip"],
                                                    self.opts["tension_filter_time"]))
        self.measured = MeasuredRun(self.setup, keep_all=False)  # constant memory
        self.controller_phase = WAITING
        self.disagree_since: float | None = None
        self.events: list[dict] = []
        self.mode = MODE_RUN
        self.summary_sent = False
        self.hold_confirmed = False
        self.last_state_wall: float | None = None
        self.sim_time = -math.inf
        self.bad_states = 0
        self.start = MissionStart(self.setup, keep=STATES_BEFORE_START)
        self.mode_pub = self.create_publisher(String, names.SUPERVISOR_MODE, qos.LATCHED)
        self.summary_pub = self.create_publisher(String, names.SUMMARY, qos.LATCHED)
        self.diag_pub = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, qos.DIAGNOSTICS)
        # Commands before states (the first command starts the mission's account,
        # whichever states came with it), both on the hot path (ros.runner): every
        # sample of the streams is read, none waits for a full executor turn.
        self.hot_subscriptions = (
            self.create_subscription(JointState, names.COMMAND, self.on_command, qos.STREAM),
            self.create_subscription(JointState, names.STATE, self.on_state, qos.STREAM))
        self.create_subscription(String, names.PHASE, self.on_phase, qos.LATCHED)
        for name, handler in ((names.HOLD, self.on_hold), (names.RESUME, self.on_resume),
                              (names.ABORT, self.on_abort), (names.RESET, self.on_reset)):
            self.create_service(Trigger, name, handler)
        # Wall clock: STALE must be noticed precisely when sim time has stopped.
        self.create_timer(DIAGNOSTICS_PERIOD, self.publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.set_mode(MODE_RUN, "start-up")

    # ------------------------------------------------------------ mode
    def set_mode(self, mode: str, why: str) -> None:
        if self.mode == MODE_ABORT and mode != MODE_ABORT:
            return  # an abort is final
        self.mode = mode
        if mode == MODE_RUN:  # the tracker's schedule clock stops and goes on as the controller's
            self.tracker.resume(self.sim_time)
        else:
            self.tracker.hold(self.sim_time)
        self.mode_pub.publish(String(data=mode))
        self.event(f"mode {mode}: {why}")

    def event(self, text: str) -> None:
        self.events.append({"t_s": self.sim_time, "event": text})
        self.get_logger().info(text)

    def on_hold(self, request, response):
        self.set_mode(MODE_HOLD, "operator hold")
        response.success, response.message = self.mode == MODE_HOLD, self.mode
        return response

    def on_resume(self, request, response):
        if self.monitor.level == PROTECTION_TRIP:
            response.success, response.message = False, "tension trip latched: reset first"
        elif self.mode == MODE_ABORT:
            response.success, response.message = False, "aborted: a mission cannot resume"
        else:
            self.set_mode(MODE_RUN, "operator resume")
            response.success, response.message = True, self.mode
        return response

    def on_abort(self, request, response):
        self.set_mode(MODE_ABORT, "operator abort")
        response.success, response.message = True, self.mode
        return response

    def on_reset(self, request, response):
        was = self.monitor.level
        self.monitor.reset()
        self.event(f"reset (tension protection was {was})")
        response.success, response.message = True, f"trip cleared; mode stays {self.mode}"
        return response

    # ------------------------------------------------------------ inputs
    def on_phase(self, msg: String) -> None:
        self.controller_phase = msg.data

    def on_command(self, msg: JointState) -> None:
        if not self.start.started:  # the first command: the mission starts at its state
            for sample in self.start.begin(convert.stamp_ns(msg.header.stamp)):
                self.take(sample)

    def on_state(self, msg: JointState) -> None:
        try:
            sample = convert.state_from_message(msg)
        except convert.MessageError as exc:
            self.bad_states += 1
            self.get_logger().error(f"state ignored: {exc}", throttle_duration_sec=1.0)
            return
        self.last_state_wall = time.monotonic()
        for ready in self.start.add(sample):
            self.take(ready)

    def take(self, sample) -> None:
        """One state, at mission time, into the phase tracker, the ledger and the
        protection."""
        t, state, torque, tension = sample.t, sample.state, sample.torque, sample.tension
        if self.summary_sent or t <= self.sim_time:
            return  # after the end, or a state offered again (lockstep resend)
        self.sim_time = t
        before, entered = self.tracker.phase, len(self.tracker.transitions)
        phase = self.tracker.update(t, state)[0].name
        if phase != before:
            self.event(f"measured phase {phase}")
        self.measured.add(t, state, torque, tension,
                          pin=len(self.tracker.transitions) != entered)
        level = self.monitor.level
        if self.monitor.update(t, tension) == PROTECTION_TRIP and level != PROTECTION_TRIP:
            self.event(f"tension trip: filtered {self.monitor.filtered:.6g} N >= "
                       f"{self.opts['tension_trip']:.6g} N")
            self.set_mode(self.opts["trip_action"], "tension trip")
            self.publish_summary(OUTCOME_TRIPPED)
        if self.mode == MODE_HOLD and not self.hold_confirmed and state.length_rate == 0.0:
            self.hold_confirmed = True  # the measured state shows the hold took effect
            self.event(f"sling held: winch stopped, hub at {state.theta_dot:.6g} rad/s")
            if self.monitor.level == PROTECTION_TRIP:
                self.publish_summary(OUTCOME_TRIPPED)
        elif self.mode != MODE_HOLD:
            self.hold_confirmed = False
        self.check_agreement(t, phase)
        if phase == COMPLETE and self.monitor.level != PROTECTION_TRIP:
            self.finish(OUTCOME_COMPLETE)  # a latched trip is never a completed mission
        elif self.controller_phase == ABORTED:
            self.finish(OUTCOME_ABORTED)

    def check_agreement(self, t: float, phase: str) -> None:
        ctrl = self.controller_phase
        if ctrl in (WAITING, ABORTED) or ctrl == phase or self.mode != MODE_RUN:
            self.disagree_since = None
            return
        if self.disagree_since is None:
            self.disagree_since = t

    @property
    def disagreement(self) -> bool:
        return (self.disagree_since is not None
                and self.sim_time - self.disagree_since > self.opts["phase_grace"]
                + self.mission.control_period)

    def publish_summary(self, outcome: str) -> dict:
        """The run so far as the sensors saw it (latched: a late reader gets it too)."""
        summary = self.measured.summary(self.tracker.transitions)
        summary.update(steps=self.measured.samples - 1, events=self.events, outcome=outcome,
                       held=self.hold_confirmed,
                       peak_filtered_tension_N=self.monitor.peak_filtered,
                       tension_warn_N=self.opts["tension_warn"],
                       tension_trip_N=self.opts["tension_trip"])
        self.summary_pub.publish(String(data=json.dumps(jsonable(summary))))
        return summary

    def finish(self, outcome: str) -> None:
        """The mission has ended: publish its summary and stop accumulating."""
        self.summary_sent = True
        self.event(f"mission {outcome}")
        self.publish_summary(outcome)

    # ------------------------------------------------------------ diagnostics
    def publish_diagnostics(self) -> None:
        level, message = DiagnosticStatus.OK, "ok"
        if self.last_state_wall is None or (time.monotonic() - self.last_state_wall
                                            > self.opts["stale_timeout"]):
            level, message = DiagnosticStatus.STALE, "no state received"
        elif self.monitor.level == PROTECTION_TRIP:
            level, message = DiagnosticStatus.ERROR, f"tension trip latched ({self.mode})"
        elif self.mode == MODE_ABORT:
            level, message = DiagnosticStatus.ERROR, ABORTED
        elif self.monitor.level == PROTECTION_WARN:
            level, message = DiagnosticStatus.WARN, "tension above the warning threshold"
        elif self.disagreement:
            level, message = DiagnosticStatus.WARN, (
                f"phase disagreement: controller {self.controller_phase}, "
                f"measured {self.tracker.phase}")
        elif self.mode == MODE_HOLD:
            level, message = DiagnosticStatus.WARN, "held"
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        filtered = self.monitor.filtered
        array.status = [convert.status(self.get_name(), level, message, {
            names.SIM_TIME_KEY: f"{max(self.sim_time, 0.0):.9f}", "measured_phase": self.tracker.phase,
            "controller_phase": self.controller_phase, "mode": self.mode,
            "tension_filtered_N": "nan" if filtered is None else f"{filtered:.6g}",
            "protection": self.monitor.level, "mission_time_planned_s": f"{self.setup.plan.mission_time:.3f}",
            "summary_published": self.summary_sent, "bad_states": self.bad_states})]
        self.diag_pub.publish(array)


def main(args: list[str] | None = None) -> int:
    return run_node(SupervisorNode, args)


if __name__ == "__main__":
    sys.exit(main())
