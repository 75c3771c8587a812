"""sling_supervisor_node: watches the measured state, independently of the
controller. Tracks the mission phase (and flags disagreement with the
controller's); holds the measured state in the safety envelope (core.safety:
tension, slack, hub rate and reversal, tether angle, tracking of the offline
prediction; limits from that prediction unless given) with a latched trip that
holds or aborts until reset; times the loop (state->command latency, deadline
misses, a silent controller trips, a silent plant fails the mission; its own
stall, seen in its own timer, is not blamed on them, and a long one trips); trips on a
foreign publisher of the state or command stream or of its mode (ros.guard); publishes
/sling/telemetry for every state it takes (power, energies, nominal values,
tracking errors, latency: core.supervision.TELEMETRY), /diagnostics (OK / WARN /
ERROR, STALE when no new state comes) and, at the end, the mission summary with
its outcome. Its account begins with the state the
controller's first command answers.
"""
from __future__ import annotations

import dataclasses
import json
import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from sling_ros.core.errors import SlingError
from sling_ros.core.phases import PhaseSequence, Resolution, prepare
from sling_ros.core.safety import (LIMITS, CommandTiming, Envelope, OwnStall, Prediction,
                                   Protection, outcome)
from sling_ros.core.summary import jsonable
from sling_ros.core.supervision import MeasuredRun, MissionStart, telemetry
from sling_ros.core.vocabulary import (ABORTED, COMPLETE, DRIVERS, LOCKSTEP, MODE_ABORT,
                                       MODE_HOLD, MODE_RUN, OUTCOME_TRIPPED, PROTECTION_TRIP,
                                       PROTECTION_WARN, WAITING)
from sling_ros.nodes import (CONTROLLER, DRIVE, MODE_REPEAT, SIM, SUPERVISOR, SUPERVISOR_TIMEOUT,
                             command_timeout)
from sling_ros.ros import convert, names, qos
from sling_ros.ros.guard import PublisherGuard
from sling_ros.ros.params import declare_checked, declare_mission
from sling_ros.ros.runner import run_node

SPEC = SUPERVISOR
DIAGNOSTICS_PERIOD = 0.5  # s wall
STATES_BEFORE_START = 1000  # kept until the first command says which one the mission starts at


def shown(name: str, value) -> str:
    """A parameter's value for an event: a number with its unit, or the text."""
    return f"{value:g} {SPEC.param(name).unit}".strip() if isinstance(value, float) else str(value)


class SupervisorNode(Node):
    def __init__(self):
        super().__init__(SPEC.name)
        self.mission = declare_mission(self)
        self.opts = opts = declare_checked(self, SPEC.params)
        self.setup = prepare(self.mission)
        # the mission's phases, on measured states
        self.tracker = PhaseSequence(self.setup, Resolution(opts["length_resolution"],
                                                            opts["rate_resolution"]))
        self.prediction = Prediction(self.setup)
        self.envelope = Envelope.around(self.prediction, **{k: opts[k] for k in LIMITS})
        self.protection = Protection(self.envelope, self.prediction)
        wall_period = self.mission.control_period / opts["real_time_factor"]
        self.lockstep = lockstep = opts["mode"] == LOCKSTEP  # the plant waits for commands:
        # no deadline, only a stall, and no new state while the controller is silent
        deadline = opts["command_deadline"] or (math.inf if lockstep else wall_period)
        timeout = ((opts["command_timeout"] or opts["stale_timeout"]) if lockstep
                   else command_timeout(opts["command_timeout"], wall_period))
        self.timing = CommandTiming(deadline, timeout)
        # beyond the loop's timeout (and two of its mode's repeats) this node did not
        # run; beyond the controller's supervisor_timeout the controller held without it
        self.own_stall = OwnStall(max(timeout, 2 * MODE_REPEAT))
        self.measured = MeasuredRun(self.setup, keep_all=False)  # constant memory
        self.controller_phase = WAITING
        self.disagree_since: float | None = None
        self.events: list[dict] = []
        self.drives_error: str | None = None  # the drive node's ERROR before the start
        self.violations: list[str] = []  # what keeps a mission that ends from being complete
        self.mode = MODE_RUN
        self.ever_held = False  # the prediction is tracked only until the first hold
        self.summary_sent = False
        self.hold_confirmed = False
        self.lost: str | None = None  # what was lost: the plant's states
        self.last_new_state_wall: float | None = None
        self.new_states = 0  # the plant's stream: its rate and age in the diagnostics
        self._reported = (time.monotonic(), 0)  # (wall, new_states) at the last report
        self.sim_time = -math.inf
        self.bad_states = 0
        self.start = MissionStart(self.setup, keep=STATES_BEFORE_START)
        self.mode_pub = self.create_publisher(String, names.SUPERVISOR_MODE, qos.LATCHED)
        self.summary_pub = self.create_publisher(String, names.SUMMARY, qos.LATCHED)
        self.diag_pub = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, qos.DIAGNOSTICS)
        self.telemetry_pub = self.create_publisher(JointState, names.TELEMETRY,
                                                   qos.stream(opts["mode"]))
        # Commands before states (the first command starts the mission's account,
        # whichever states came with it), both on the hot path (ros.runner): every
        # sample of the streams is read, none waits for a full executor turn; so is
        # the mode's repetition.
        self.streams = (
            self.create_subscription(JointState, names.COMMAND, self.on_command,
                                     qos.stream(opts["mode"])),
            self.create_subscription(JointState, names.STATE, self.on_state,
                                     qos.stream(opts["mode"])))
        self.hot_path = (*self.streams, self.create_timer(
            MODE_REPEAT, self.repeat_mode, clock=Clock(clock_type=ClockType.STEADY_TIME)))
        # who publishes the loop's streams (ros.guard): a foreign publisher trips
        # and of its own mode, which the controller obeys
        self.stream_guards = (PublisherGuard(self, names.STATE,
                                             None if opts["mode"] == DRIVERS else {SIM.name}),
                              PublisherGuard(self, names.COMMAND, {CONTROLLER.name}),
                              PublisherGuard(self, names.SUPERVISOR_MODE, {SPEC.name}))
        self.create_subscription(String, names.PHASE, self.on_phase, qos.LATCHED)
        self.create_subscription(DiagnosticArray, names.DIAGNOSTICS, self.on_diagnostics,
                                 qos.DIAGNOSTICS)
        for name, handler in ((names.HOLD, self.on_hold), (names.RESUME, self.on_resume),
                              (names.ABORT, self.on_abort), (names.RESET, self.on_reset)):
            self.create_service(Trigger, name, handler)
        # Wall clock: STALE must be noticed precisely when sim time has stopped.
        self.create_timer(DIAGNOSTICS_PERIOD, self.publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.set_mode(MODE_RUN, "start-up")
        self.add_on_set_parameters_callback(self.on_set_parameters)

    # ------------------------------------------------------------ mode
    def set_mode(self, mode: str, why: str) -> None:
        if self.mode == MODE_ABORT and mode != MODE_ABORT:
            return  # an abort is final
        self.mode = mode
        if mode == MODE_RUN:  # the tracker's schedule clock stops and goes on as the controller's
            self.tracker.resume(self.sim_time)
        else:
            self.ever_held = True
            self.tracker.hold(self.sim_time)
        self.mode_pub.publish(String(data=mode))
        self.event(f"mode {mode}: {why}")

    def on_set_parameters(self, params) -> SetParametersResult:
        """The limits settable while it runs (nodes.SUPERVISOR, `runtime`), validated
        like at start-up, all or none; each change is an event. (rclpy refuses the
        read-only rest before this is called.)"""
        changes = {}
        for param in params:
            spec = SPEC.param(param.name)
            if spec is None or not spec.runtime:
                return SetParametersResult(successful=False,
                                           reason=f"{param.name}: set at start-up only")
            try:
                value = spec.check(param.value)
            except SlingError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            if value is None:
                return SetParametersResult(successful=False, reason=(
                    f"{param.name}: give a value; the derived one is "
                    f"{getattr(self.envelope, param.name):g} {spec.unit}"))
            changes[param.name] = value
        limits = {k: v for k, v in changes.items() if k in LIMITS}
        for name, value in changes.items():
            was = getattr(self.envelope, name) if name in limits else self.opts[name]
            self.event(f"{name} set to {shown(name, value)} (was {shown(name, was)})")
        self.envelope = self.protection.envelope = dataclasses.replace(self.envelope, **limits)
        self.opts.update(changes)
        return SetParametersResult(successful=True)

    def event(self, text: str) -> None:
        self.events.append({"t_s": self.sim_time, "event": text})
        self.get_logger().info(text)

    def trip(self, reason: str) -> None:
        """A violation: latched (if no trip is), named in the events and the
        violations, the trip action taken."""
        self.protection.trip(self.sim_time, reason)
        self.violations.append(f"{reason} (t = {self.sim_time:.6g} s)")
        self.event(f"trip: {reason}")
        self.set_mode(self.opts["trip_action"], "trip")
        self.publish_summary()

    def on_hold(self, request, response):
        self.set_mode(MODE_HOLD, "operator hold")
        response.success, response.message = self.mode == MODE_HOLD, self.mode
        return response

    def on_resume(self, request, response):
        if self.protection.level == PROTECTION_TRIP:
            response.success, response.message = False, "trip latched: reset first"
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
        was = self.protection.reason
        if was is None:
            response.success, response.message = False, "no trip latched"
            return response
        self.protection.reset()
        self.event(f"reset (trip was: {was})")
        response.success, response.message = True, f"trip cleared; mode stays {self.mode}"
        return response

    # ------------------------------------------------------------ inputs
    def on_phase(self, msg: String) -> None:
        self.controller_phase = msg.data

    # The loop is timed from when the middleware received each message (its rmw receive
    # stamp), not from when this node took it: the loop's latency, not this node's.
    def on_command(self, msg: JointState, info: dict) -> None:
        stamp = convert.stamp_ns(msg.header.stamp)
        self.timing.command(stamp, convert.received_at(info))
        plant = self.stream_guards[0]
        if plant.expected is None:  # drivers mode: the plant is who publishes states now
            plant.expect_current()  # (again, until discovery has named it)
        if not self.start.started:  # the first command: the mission starts at its state
            for sample in self.start.begin(stamp):
                self.take(sample)
        self.check_publishers()

    def on_state(self, msg: JointState, info: dict) -> None:
        try:
            sample = convert.state_from_message(msg)
        except convert.MessageError as exc:
            self.bad_states += 1
            self.get_logger().error(f"state ignored: {exc}", throttle_duration_sec=1.0)
            return
        wall = time.monotonic()
        if not self.start.started or self.timing.state(sample.stamp_ns, convert.received_at(info)):
            self.last_new_state_wall = wall  # before the start, a driver's stream is news
            self.new_states += 1
        for ready in self.start.add(sample):
            self.take(ready)
        if self.start.started and self.drives_error:
            error, self.drives_error = self.drives_error, None  # once: a reset clears it
            self.trip(f"drives, before the start: {error}")
        self.check_publishers()
        self.check_liveness(wall)

    def check_publishers(self) -> None:
        """A foreign publisher on the state or command stream, or on the mode topic,
        trips: none of their messages can be trusted (ros.guard)."""
        if self.summary_sent or not self.start.started or self.protection.tripped_at is not None:
            return
        for guard in self.stream_guards:
            if guard.foreign():
                self.trip(guard.describe())
                return

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        """The drive node's ERROR (a drive fault, a lost drive, a frozen encoder) trips:
        the drives have quick-stopped by then. One before the start trips the mission
        as it starts (unless the drive node reports otherwise by then). So does the
        simulator's slack tether: its model no longer describes the sling."""
        if self.summary_sent or self.protection.tripped_at is not None:
            return
        for status in msg.status:
            if status.name == SIM.name:
                slack = next((kv.value for kv in status.values if kv.key == names.SLACK_KEY),
                             None)
                if slack and self.start.started:
                    self.trip(f"simulator: {slack}")
                    return
            if status.name != DRIVE.name:
                continue
            error = status.message if status.level == DiagnosticStatus.ERROR else None
            if not self.start.started:
                self.drives_error = error
            elif error:
                self.trip(f"drives: {error}")
                return

    def repeat_mode(self) -> None:
        self.check_own_stall(time.monotonic())
        self.mode_pub.publish(String(data=self.mode))

    def check_own_stall(self, wall: float) -> None:
        """This node did not run for a while (stopped, starved): the states it could
        not take and the commands it could not read in that time count from now,
        not against the controller or the plant. A stall beyond the controller's
        supervisor_timeout left the sling unwatched long enough for the controller to
        hold it alone: that trips, named as what it is."""
        gap = self.own_stall.beat(wall)
        if not gap:
            return
        self.timing.excuse(wall)
        if self.last_new_state_wall is not None:
            self.last_new_state_wall = max(self.last_new_state_wall, wall)
        self.event(f"supervisor stalled: it did not run for {gap:.3g} s")
        if (gap > SUPERVISOR_TIMEOUT.default and self.start.started and not self.summary_sent
                and self.protection.tripped_at is None):
            self.trip(f"supervisor stalled: it did not run for {gap:.3g} s, the sling unwatched")

    def check_liveness(self, wall: float) -> None:
        """A silent controller trips; a plant without a new state is lost (in
        lockstep, only while the controller answers: the plant waits for it). A
        plant that stops between sending a state to the supervisor and to the
        controller leaves that state unanswered: the trip's hold then waits on a
        plant that is gone, which is lost all the same. Not for this node's own
        stall (check_own_stall)."""
        self.check_own_stall(wall)
        if self.summary_sent or not self.start.started:
            return
        silent = self.timing.silent_for(wall)
        if silent > self.timing.timeout and self.protection.tripped_at is None:
            self.trip(f"controller silent: a state unanswered for {silent:.3g} s")
        elif (self.last_new_state_wall is not None
              and wall - self.last_new_state_wall > self.opts["stale_timeout"]
              and (silent <= self.timing.timeout or not self.lockstep)):
            self.lost = (f"plant silent: no new state for {wall - self.last_new_state_wall:.3g} s "
                         f"(last at {self.sim_time:.6g} s)")
            # a plant that comes back (a stall, this node's own among them) finds the
            # mission over: not one to go on with unwatched
            self.set_mode(MODE_ABORT, self.lost)
            self.finish()

    def take(self, sample) -> None:
        """One state, at mission time, into the phase tracker, the ledger, the
        protection and the telemetry."""
        t, state, torque, tension = sample.t, sample.state, sample.torque, sample.tension
        if self.summary_sent or t <= self.sim_time:
            return  # after the end, or a state offered again (lockstep resend)
        self.sim_time = t
        before, entered = self.tracker.phase, len(self.tracker.transitions)
        ph, tau = self.tracker.update(t, state)
        if ph.name != before:
            self.event(f"measured phase {ph.name}")
        self.measured.add(t, state, torque, tension,
                          pin=len(self.tracker.transitions) != entered)
        tracking = None if self.ever_held else (ph.name, tau)  # the prediction never held
        reason = self.protection.update(t, state, tension, tracking)
        if reason is None and self.protection.tripped_at is None:
            reason = self.tracker.overrun(t, state)
        self.publish_telemetry(sample, ph, tau, tracking)
        if reason is not None:
            self.trip(reason)
        if self.mode != MODE_RUN and not self.hold_confirmed \
                and self.prediction.winch_stopped(state):
            self.hold_confirmed = True  # the measured state shows the hold took effect
            self.event(f"sling held: winch stopped, hub at {state.theta_dot:.6g} rad/s")
            if self.protection.level == PROTECTION_TRIP:
                self.publish_summary()
        elif self.mode == MODE_RUN:
            self.hold_confirmed = False
        self.check_agreement(t, ph.name)
        if (ph.name == COMPLETE and self.protection.level != PROTECTION_TRIP) \
                or self.controller_phase == ABORTED:
            self.finish()  # a latched trip is never a completed mission

    def publish_telemetry(self, sample, phase, tau: float, tracking) -> None:
        ref = None if tracking is None else self.prediction.reference(*tracking)
        values = telemetry(self.measured, self.setup.plan.nominal_tension,
                           phase.nominal_angle(tau, sample.state), ref,
                           None if ref is None else self.prediction.tracking_error(
                               *tracking, sample.state),
                           self.protection.filtered, self.timing.last_latency)
        self.telemetry_pub.publish(convert.telemetry_message(sample.stamp_ns, values))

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

    def judged(self) -> tuple[str | None, list[str]]:
        """The outcome so far (None: the mission goes on) and the violations."""
        violations = list(self.violations)
        if self.timing.miss_fraction > self.opts["max_deadline_miss_fraction"]:
            violations.append(f"deadline misses {self.timing.miss_fraction:.2%} of states > "
                              f"{self.opts['max_deadline_miss_fraction']:.2%}")
        return outcome(ended=self.tracker.complete, tripped=self.protection.level == PROTECTION_TRIP,
                       aborted=self.controller_phase == ABORTED or self.mode == MODE_ABORT,
                       lost=self.lost is not None, violations=violations), violations

    def publish_summary(self) -> dict:
        """The run so far as the sensors saw it (latched: a late reader gets it too)."""
        result, violations = self.judged()
        summary = self.measured.summary(self.tracker.transitions) if self.measured.samples \
            else {}
        summary.update(steps=max(self.measured.samples - 1, 0), run_mode=self.opts["mode"],
                       events=self.events,
                       outcome=result or OUTCOME_TRIPPED, violations=violations,
                       held=self.hold_confirmed, lost=self.lost,
                       peak_filtered_tension_N=self.protection.peak_filtered,
                       tension_warn_N=self.envelope.tension_warn,
                       tension_trip_N=self.envelope.tension_trip,
                       envelope=self.envelope.as_dict(), timing=self.timing.stats())
        self.summary_pub.publish(String(data=json.dumps(jsonable(summary))))
        return summary

    def finish(self) -> None:
        """The mission has ended: publish its summary and stop accumulating."""
        self.summary_sent = True
        self.event(f"mission {self.judged()[0]}")
        self.publish_summary()

    # ------------------------------------------------------------ diagnostics
    def publish_diagnostics(self) -> None:
        wall = time.monotonic()
        for guard in self.stream_guards:
            guard.refresh()
        self.check_publishers()
        self.check_liveness(wall)
        level, message = DiagnosticStatus.OK, "ok"
        if self.last_new_state_wall is None or (wall - self.last_new_state_wall
                                                > self.opts["stale_timeout"]):
            level, message = DiagnosticStatus.STALE, self.lost or "no new state received"
        elif self.protection.level == PROTECTION_TRIP:
            level, message = DiagnosticStatus.ERROR, (f"trip latched ({self.mode}): "
                                                      f"{self.protection.reason}")
        elif self.mode == MODE_ABORT:
            level, message = DiagnosticStatus.ERROR, ABORTED
        elif self.protection.level == PROTECTION_WARN:
            level, message = DiagnosticStatus.WARN, "tension above the warning threshold"
        elif self.disagreement:
            level, message = DiagnosticStatus.WARN, (
                f"phase disagreement: controller {self.controller_phase}, "
                f"measured {self.tracker.phase}")
        elif self.mode == MODE_HOLD:
            level, message = DiagnosticStatus.WARN, "held"
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        filtered = self.protection.filtered
        timing = {k: f"{v:.6g}" if isinstance(v, float) else v
                  for k, v in self.timing.stats().items()}
        (since, counted), self._reported = self._reported, (wall, self.new_states)
        stream = {"state_rate_hz": f"{(self.new_states - counted) / max(wall - since, 1e-9):.4g}",
                  "state_age_s": "nan" if self.last_new_state_wall is None
                  else f"{wall - self.last_new_state_wall:.4g}"}
        array.status = [convert.status(self.get_name(), level, message, {
            names.SIM_TIME_KEY: f"{max(self.sim_time, 0.0):.9f}", "measured_phase": self.tracker.phase,
            "controller_phase": self.controller_phase, "mode": self.mode,
            "tension_filtered_N": "nan" if filtered is None else f"{filtered:.6g}",
            "protection": self.protection.level,
            # the limits settable at run time, as in force now (the bag has each change)
            "tension_warn_N": f"{self.envelope.tension_warn:.6g}",
            "tension_trip_N": f"{self.envelope.tension_trip:.6g}",
            "tension_filter_time_s": f"{self.envelope.tension_filter_time:.6g}",
            "trip_action": self.opts["trip_action"],
            "mission_time_planned_s": f"{self.setup.plan.mission_time:.3f}",
            "summary_published": self.summary_sent, "bad_states": self.bad_states, **timing,
            **stream,
            # what it has matched: `sling run` starts the mission only once both are in
            **{names.matched_publishers_key(sub.topic_name): sub.get_publisher_count()
               for sub in self.streams}})]
        self.diag_pub.publish(array)


def main(args: list[str] | None = None) -> int:
    return run_node(SupervisorNode, args)


if __name__ == "__main__":
    sys.exit(main())
