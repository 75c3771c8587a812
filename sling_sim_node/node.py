"""sling_sim_node: owns the core's plant, publishes /clock and the sling state,
integrates the commands. Real motor drivers replace it by serving the same
topics (msg_docs/interfaces.md).

lockstep: the state of step k waits for the command that answers it (header
stamp = the state's stamp); only then is the plant advanced one control period.
realtime: from the first command on, a timer at the control period (of wall
time: control_period / real_time_factor) advances the plant to each period
boundary and publishes the state there, holding the latest command, as hardware
does; how late each tick is (the pacing jitter) is in its diagnostics. A command
counts only if it answers one of the states of the last `command_timeout`; when
a published state has gone unanswered for that long the simulator holds the
sling itself (the core's SafeHold: winch stopped, hub rate held), as drives
must, until a valid command comes. That time is counted in the simulator's
ticks (control periods it ran), not from the last command: a simulator process
that stalls publishes nothing the controller could answer, and the answer to
its last state may still be in transit when it resumes.
In every mode it applies commands only while the controller alone publishes
them (ros.guard). A slack tether inside a step (tension < 0 at one of the plant's
integration points), where the taut-tether equations stop describing the sling, is
reported at once as an ERROR naming it, on which the supervisor trips; the plant
goes on, as the only model there is, so that the trip's hold has a plant to hold.
"""
from __future__ import annotations

import math
import sys
import time
from collections import deque

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock as RosClock, ClockType
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from sling_ros.core.config import check_simulated
from sling_ros.core.controller import SafeHold
from sling_ros.core.errors import CommandError
from sling_ros.core.phases import prepare
from sling_ros.core.plant import Slack
from sling_ros.core.safety import CommandTiming, LatencyHistogram
from sling_ros.core.simulate import warm_up
from sling_ros.core.timebase import nanoseconds, sample_time
from sling_ros.core.vocabulary import REALTIME
from sling_ros.nodes import CONTROLLER, SIM, command_timeout
from sling_ros.ros import convert, names, qos
from sling_ros.ros.guard import PublisherGuard
from sling_ros.ros.params import declare_checked, declare_mission
from sling_ros.ros.runner import run_node

SPEC = SIM
RESEND_PERIOD = 0.25  # s wall: re-offer an unanswered lockstep state (discovery, late peers)
MAX_STEPS_PER_TICK = 500  # realtime: beyond this the sim falls behind (and reports it)


class SimNode(Node):
    def __init__(self):
        super().__init__(SPEC.name)
        self.mission = declare_mission(self)
        check_simulated(self.mission)
        opts = declare_checked(self, SPEC.params)
        self.mode, self.rtf = opts["mode"], opts["real_time_factor"]
        setup = prepare(self.mission)
        ic = setup.initial
        self.plant = setup.plant()
        warm_up(setup)  # the compiled kernel loaded before the start, not on the clock
        self.t0, self.dt, self.k = ic.time, self.mission.control_period, 0
        self.command = (0.0, 0.0)  # held in realtime mode
        # realtime command watchdog (wall time): the simulator's own safe hold
        # the default: 3 control periods of the plant's time; a command's age in plant
        # time is what its effect depends on (30 ms of wall time at 5x admitted commands
        # 15 periods old, and a loaded machine's realtime run went unstable)
        self.command_timeout = command_timeout(opts["command_timeout"], self.dt / self.rtf)
        self.current = deque(maxlen=math.ceil(self.command_timeout * self.rtf / self.dt) + 1)
        # publish -> valid command, on the clock of ticks run (half a tick of slack: a
        # state published at one tick is silent at the tick command_timeout later)
        self.answers = CommandTiming(timeout=self.command_timeout - self.dt / self.rtf / 2)
        self.ticks = 0  # realtime: pacing ticks that advanced the plant
        self.safe_hold = SafeHold(setup)
        self.holding = False  # the watchdog fired: the simulator holds the sling itself
        self.watchdog_events = self.stale = 0
        self.rejected = self.clamped = self.published = self.failed_publishes = 0
        self.last_problem = ""
        self.slack: Slack | None = None  # the first slack tether
        self.state_pub = self.create_publisher(JointState, names.STATE, qos.stream(self.mode))
        self.clock_pub = self.create_publisher(Clock, names.CLOCK, qos.stream(self.mode))
        self.diag_pub = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, qos.DIAGNOSTICS)
        commands = self.create_subscription(JointState, names.COMMAND, self.on_command,
                                            qos.loop_input(self.mode))
        self.commanders = PublisherGuard(self, names.COMMAND, {CONTROLLER.name})
        self.foreign = 0  # commands refused while a foreign node published commands
        self.last_publish = 0.0
        self.wall0: float | None = None  # realtime: when the pacing timer started
        self.wall_period = self.dt / self.rtf
        self.jitter = LatencyHistogram()  # realtime: how late each tick came after its boundary
        # realtime: the period boundaries start with the first command (on_command)
        self.pacer = self.create_timer(self.wall_period, self.pace,
                                       clock=RosClock(clock_type=ClockType.STEADY_TIME))
        self.pacer.cancel()
        # the loop's critical path (ros.runner): each command, and in realtime each tick
        self.hot_path = (commands, self.pacer)
        self.resender = self.create_timer(RESEND_PERIOD, self.resend)
        self.create_timer(1.0, self.report)
        self.publish()

    @property
    def now(self) -> float:
        return sample_time(self.t0, self.k, self.dt)

    @property
    def ran(self) -> float:
        """Wall time the pacer has run (s): its ticks, each one period."""
        return self.ticks * self.wall_period

    def publish(self) -> None:
        t = self.now
        try:
            self.clock_pub.publish(Clock(clock=convert.stamp(t)))
            self.state_pub.publish(convert.state_message(t, self.plant.measure()))
        except _rclpy.RCLError as exc:
            # A reliable reader so far behind that the history is full (measured: a
            # recorder that fell 5000 samples behind a lockstep run): counted, and in
            # lockstep offered again by `resend`, as the plant waits for its command.
            self.failed_publishes += 1
            self.last_problem = f"state of {t:.9f} s not published: {exc}"
            self.get_logger().error(self.last_problem, throttle_duration_sec=1.0)
            return
        self.last_publish = time.monotonic()
        self.current.append(nanoseconds(t))
        self.answers.state(self.current[-1], self.ran)
        self.published += 1

    def step(self, torque: float, winch_rate: float) -> bool:
        """Advance one period; a non-finite command is rejected, never integrated."""
        try:
            applied = self.plant.step(self.dt, torque, winch_rate)
        except CommandError as exc:
            self.rejected += 1
            self.last_problem = str(exc)
            self.get_logger().error(f"rejected: {exc}", throttle_duration_sec=1.0)
            return False
        if applied.clamped:
            self.clamped += 1
            self.last_problem = f"command clamped by {', '.join(applied.clamped)}"
        self.k += 1
        if self.slack is None and (slack := self.plant.slack(self.now - self.dt, self.dt)):
            self.slack = slack
            self.get_logger().error(slack.describe())
            self.report()  # now, not at the next report: the supervisor trips on it
        return True

    def on_command(self, msg: JointState) -> None:
        if self.commanders.foreign():  # no command can be trusted: none is applied
            self.foreign += 1
            self.last_problem = f"commands refused: {self.commanders.describe()}"
            return
        try:
            stamp_ns, torque, rate = convert.command_from_message(msg)
        except convert.MessageError as exc:
            self.rejected += 1
            self.last_problem = str(exc)
            self.get_logger().error(f"rejected: {exc}", throttle_duration_sec=1.0)
            return
        if self.mode == REALTIME:
            if not (math.isfinite(torque) and math.isfinite(rate)):
                self.rejected += 1
                self.last_problem = f"non-finite command ({torque!r}, {rate!r}) ignored"
            elif stamp_ns not in self.current:
                self.stale += 1
                self.last_problem = (f"command answering a state of {stamp_ns / 1e9:.9f} s ignored: "
                                     f"not one of the last {self.command_timeout:g} s")
            else:
                self.command = (torque, rate)
                self.answers.command(stamp_ns, self.ran)
                if self.wall0 is None:  # the first command: period boundaries from now on
                    self.wall0 = time.monotonic()
                    self.pacer.reset()
                    self.resender.cancel()  # the pacer publishes now (and its wake-ups cost
                    # a full executor turn each, ~0.8 ms: most of a 1 kHz period)
                if self.holding:  # commands again: the hold is over
                    self.holding = False
                    self.safe_hold.release()
                    self.get_logger().warn("commands again: the safe hold is over")
            return
        if stamp_ns != nanoseconds(self.now):
            return  # answers an earlier state (a resend): already integrated
        self.answers.command(stamp_ns, self.ran)
        if self.step(torque, rate):
            self.publish()

    def resend(self) -> None:
        """Offer the current state again while nobody answers (start-up, late peers)."""
        if time.monotonic() - self.last_publish >= RESEND_PERIOD:
            self.publish()

    def pace(self) -> None:
        """A period boundary has passed: advance the plant to it and publish the state."""
        now = time.monotonic()
        due = int((now - self.wall0) / self.wall_period)
        if due > self.k:  # how late the oldest boundary not yet published is (a tick more
            # than a period late publishes several states at once)
            self.jitter.add(now - self.wall0 - (self.k + 1) * self.wall_period)
            self.ticks += 1
        if not self.holding and self.answers.silent(self.ran):
            self.holding = True
            self.watchdog_events += 1
            self.get_logger().error(f"a state unanswered for {self.command_timeout:g} s: "
                                    "holding the sling safely")
        for _ in range(min(due - self.k, MAX_STEPS_PER_TICK)):
            command = self.safe_hold.command(self.plant.state) if self.holding else self.command
            if not self.step(*command):
                self.command = (0.0, 0.0)
                continue
            self.publish()

    def report(self) -> None:
        level = DiagnosticStatus.OK
        message = f"{self.mode}, t = {self.now:.3f} s"
        if self.rejected or self.clamped or self.stale or self.failed_publishes:
            level = DiagnosticStatus.WARN
            message += f"; {self.last_problem}"
        if self.commanders.foreign():
            level = DiagnosticStatus.ERROR
            message += f"; commands refused: {self.commanders.describe()}"
        self.commanders.refresh()
        slack = {} if self.slack is None else {names.SLACK_KEY: self.slack.describe()}
        if self.slack:
            level = DiagnosticStatus.ERROR
            message += f"; {self.slack.describe()}"
        if self.holding:
            level = DiagnosticStatus.ERROR
            message += (f"; a state unanswered for {self.command_timeout:g} s: holding the sling "
                        f"(winch stopped, hub at {self.safe_hold.rate} rad/s)")
        if self.wall0 is not None:
            lag = (time.monotonic() - self.wall0) * self.rtf - self.now
            if lag > 10 * self.dt:
                level = DiagnosticStatus.WARN
                message += f"; behind the wall clock by {lag:.3f} s of sim time"
        array = DiagnosticArray()
        array.header.stamp = convert.stamp(self.now)
        pacing = {} if self.mode != REALTIME else {
            f"{names.PACING_KEY_PREFIX}{q}_ms": f"{1e3 * self.jitter.percentile(n):.4g}"
            for q, n in (("p50", 50), ("p99", 99), ("max", 100))}
        array.status = [convert.status(self.get_name(), level, message, {
            names.SIM_TIME_KEY: f"{self.now:.9f}", "steps": self.k,
            "published_states": self.published, "failed_publishes": self.failed_publishes,
            "rejected_commands": self.rejected, "stale_commands": self.stale,
            "clamped_commands": self.clamped, names.WATCHDOG_EVENTS_KEY: self.watchdog_events,
            "foreign_commands": self.foreign,
            **pacing, **slack})]
        self.diag_pub.publish(array)


def main(args: list[str] | None = None) -> int:
    return run_node(SimNode, args)


if __name__ == "__main__":
    sys.exit(main())
