"""sling_drive_node: the motor drivers of a real (or emulated) rig, a managed
lifecycle node that serves the plant's side of the contract (msg_docs/drives.md).

The rig file (parameter `rig`) names the backend: CANopen CiA-402 drives, ODrive
axes (CANSimple), or a rig ros2_control drives. configure: open the bus, find
and identify the drives, set their modes, scaling and watchdogs. activate: both
axes enabled; a cycle thread then samples the drives every control period (a
SYNC, or their next feedback), publishes /sling/joint_states stamped with the
sample's time, and sends each command as it arrives. Until the first valid
command the drives hold zero targets; whenever none has come for
`command_timeout` after it, the node holds the sling itself (core SafeHold:
winch stopped, hub rate held). deactivate (and SIGINT,
SIGTERM): the safe hold until the winch has stopped, then both axes disabled. A
drive fault, a lost drive, missing feedback, a frozen encoder or a safe hold
that does not hold (the hub off the held rate by HOLD_LOST) is an error: each
axis's quick stop, no more states (the supervisor sees the plant lost), ERROR on
/diagnostics, and the node goes to UNCONFIGURED. Trigger services enable,
disable, halt (quick stop) and recover (fault reset into a disabled state;
enabling again is a separate `enable`).
"""
from __future__ import annotations

import math
import sys
import threading
import time
from collections import deque

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy._rclpy_pybind11 import RCLError
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from sling_ros.core.controller import SafeHold
from sling_ros.core.errors import SlingError
from sling_ros.core.phases import prepare
from sling_ros.core.plant import Measurement, state_after
from sling_ros.core.safety import LatencyHistogram
from sling_ros.core.simulate import warm_up
from sling_ros.core.timebase import nanoseconds
from sling_ros.core.vocabulary import DRIVERS
from sling_ros.drives import backend_for
from sling_ros.drives.monitor import FeedbackMonitor
from sling_ros.drives.rig import ROS2_CONTROL, load_rig
from sling_ros.nodes import CONTROLLER, DRIVE, command_timeout
from sling_ros.ros import convert, names, qos
from sling_ros.ros.guard import PublisherGuard
from sling_ros.ros.params import declare_checked, declare_mission
from sling_ros.ros.ros2_control import Ros2ControlBackend
from sling_ros.ros.runner import run_node

SPEC = DRIVE
SERVICES = {  # Trigger service -> (the backend's action, its answer)
    "enable": ("enable", "enabled"),
    "disable": ("disable", "disabled"),
    "halt": ("quick_stop", "quick stop"),
    "recover": ("fault_reset", "fault reset, disabled (CiA-402: SWITCH ON DISABLED; ODrive: "
                               "IDLE); enable is separate"),
}
RESEND_PERIOD = 0.25  # s between samples before the first command
STOP_WAIT = 5.0  # s of safe hold for the winch to stop before the axes are disabled
HOLD_LOST = 0.1  # of the held hub rate: a hold off by more stops the drives (it holds within 1.2 %)
WINCH_STOPPED = 1e-4  # m/s


class DriveNode(LifecycleNode):
    def __init__(self):
        super().__init__(SPEC.name)
        self.mission = declare_mission(self)
        opts = declare_checked(self, SPEC.params)
        self.rig = load_rig(opts["rig"])  # a bad rig file stops the node here, named
        self.setup = prepare(self.mission)
        warm_up(self.setup)
        self.dt = self.mission.control_period
        self.command_timeout = command_timeout(opts["command_timeout"], self.dt)
        self.backend = None
        self.thread: threading.Thread | None = None
        self.cycling = threading.Event()
        self.first_command = threading.Event()
        self.offered = threading.Event()  # a command came before the first (taken or refused)
        self.lock = threading.Lock()  # commands and the hold: executor and cycle thread
        self.hold = SafeHold(self.setup)
        self.holding = True  # no command yet: the drive node holds the sling itself
        self.last_command = -math.inf
        self.mission_start = -math.inf  # the time of the sample the first command answers
        self.current = deque(maxlen=math.ceil(self.command_timeout / self.dt) + 1)
        self.latest = None  # the last RigSample
        self.applied = (0.0, 0.0)  # the command the drives apply until the next SYNC
        self.identity: dict = {}
        self.problem = ""  # the error that stopped the drives
        self.watchdog_events = self.rejected = self.foreign = self.published = 0
        self.skipped_syncs = 0  # grid points a stall of the cycle thread passed
        self.monitor = FeedbackMonitor(self.rig, self.dt)
        self.jitter = LatencyHistogram()  # how late each cycle's SYNC went out
        self.state_pub = self.create_publisher(JointState, names.STATE, qos.stream(DRIVERS))
        self.diag_pub = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, qos.DIAGNOSTICS)
        self.create_subscription(JointState, names.COMMAND, self.on_command,
                                 qos.loop_input(DRIVERS))
        self.commanders = PublisherGuard(self, names.COMMAND, {CONTROLLER.name})
        for name, (action, done) in SERVICES.items():
            self.create_service(Trigger, f"{self.get_name()}/{name}",
                                lambda request, response, a=action, d=done:
                                self._service(response, a, d))
        self.create_timer(1.0, self.report)

    # lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.rig.backend == ROS2_CONTROL:
            self.backend = Ros2ControlBackend(self.rig, self.dt, self.setup)
        else:
            self.backend = backend_for(self.rig, self.dt)
        try:
            self.identity = self.backend.configure()
        except SlingError as exc:
            return self._refuse("configure", exc)
        self.problem = ""
        self.get_logger().info(f"drives found: {self.identity}")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        ic = self.setup.initial.state
        try:
            self.backend.activate(ic.length, ic.theta)
        except SlingError as exc:
            return self._refuse("activate", exc)
        self.holding, self.last_command, self.mission_start = True, -math.inf, -math.inf
        self.hold.release()
        self.current.clear()  # a command answering an earlier activation's state is stale
        self.monitor.reset()
        self.first_command.clear()
        self.cycling.set()
        self.thread = threading.Thread(target=self._cycle, name="bus-cycle", daemon=True)
        self.thread.start()
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_safely()
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._close()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_safely()
        self._close()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._quick_stop()
        self._close()
        return TransitionCallbackReturn.SUCCESS

    def _refuse(self, transition: str, exc: Exception) -> TransitionCallbackReturn:
        self.problem = f"{transition}: {exc}"
        self.get_logger().error(self.problem)
        self._quick_stop()
        self._close()
        return TransitionCallbackReturn.FAILURE

    def _close(self) -> None:
        if self.backend is not None:
            self.backend.close()
            self.backend = None

    def before_exit(self, executor, deadline: float) -> None:
        """A signal ends the node: the drives are left held, then disabled, first."""
        self._stop_safely(min(deadline, time.monotonic() + STOP_WAIT))

    def destroy_node(self):
        self._stop_safely()  # if it ends otherwise
        self._close()
        return super().destroy_node()

    # the bus cycle
    def _cycle(self) -> None:
        """Until the first command, a sample every RESEND_PERIOD, or three a heartbeat
        timeout (an ODrive's watchdog is fed by each cycle's setpoints), the rig at
        rest with zero targets, and a period after a refused answer; from then on one every control period: on the node's
        clock (CiA-402: its SYNC), or on the drives' when they pace the cycle (each
        cycle takes their next feedback as it comes). The node's clock continues the
        period grid of the sample the first command answers, where the mission's
        clock starts (a SYNC at once if that grid's next is already past); the
        grid points a stall has passed are skipped, not sent in a burst."""
        while self.cycling.is_set() and not self.first_command.is_set():
            self.offered.clear()
            self._cycle_once()
            if self.offered.wait(min(RESEND_PERIOD, self.rig.timing["heartbeat_timeout"] / 3)) \
                    and not self.first_command.is_set():
                # refused (its publisher not yet named by discovery, an older sample),
                # though the controller's clock started at the sample it answered: the
                # start slips a period, not this wait (168 ms once: the tether wrapped)
                time.sleep(self.dt)
        start, k, last = max(self.mission_start, time.monotonic() - self.dt), 0, None
        while self.cycling.is_set():
            if self.backend.paced_by_drives:  # how far this cycle's period is off
                now = time.monotonic()
                if last is not None:
                    self.jitter.add(abs(now - last - self.dt))
                last = now
            else:
                k += 1
                late = time.monotonic() - (start + k * self.dt)
                if late > self.dt:
                    self.skipped_syncs += int(late / self.dt)
                    k += int(late / self.dt)
                due = start + k * self.dt
                time.sleep(max(0.0, due - time.monotonic()))
                self.jitter.add(max(0.0, time.monotonic() - due))  # how late this SYNC goes out
            self._cycle_once()

    def _cycle_once(self) -> None:
        """One SYNC: publish the sample, hold the sling if commands are stale. After an
        error of the rig the drives' own quick stop acts: commands are no longer
        applied, fresh samples still published (what the rig does is recorded)."""
        try:
            sample = self.backend.cycle()
            found = self.monitor.check(sample, self.backend.status(),
                                       moving=self.first_command.is_set())
            # a bus off named first: it explains the symptoms that follow (heartbeats, feedback)
            trouble = (self.backend.bus_errors.problem() if self.backend.bus_errors else "") \
                or found
        except SlingError as exc:
            sample, trouble = None, str(exc)
        if trouble and not self.problem:
            self._fail(trouble)
        if sample is None or sample.missing or not self.monitor.measurable:
            return  # never a stale or untrusted sample as a new state (the plant is lost)
        self.latest = sample
        m = Measurement(sample.state, sample.torque, sample.tension, 0.0, 0.0, 0.0, 0.0)
        self.current.append(nanoseconds(sample.time))
        try:
            self.state_pub.publish(convert.state_message(sample.time, m))
            self.published += 1
        except RCLError:  # the node is shutting down: the hold goes on without states
            pass
        if self.problem:
            return
        with self.lock:  # against on_command: a hold begins or ends whole
            if not (self.first_command.is_set()
                    and time.monotonic() - self.last_command > self.command_timeout):
                return
            if not self.holding:
                self.holding = True
                self.hold.release()  # this hold holds the rate it begins at
                self.watchdog_events += 1
                self.get_logger().error(f"no valid command for {self.command_timeout:g} s: "
                                        "holding the sling safely")
            # drives that apply a command a cycle late (CiA-402: from the next SYNC):
            # hold the state the one they apply now leads to (the hold's partial gain
            # copes when a loaded bus makes it a cycle more or less)
            state = state_after(self.setup.params, sample.state, self.dt, *self.applied,
                                periods=self.backend.command_delay_cycles)
            self._command(*self.hold.command(state))
            held, rate = self.hold.rate, sample.state.theta_dot
        if abs(rate - held) > HOLD_LOST * abs(held):  # a hub grabbed, a hold out of reach
            self._fail(f"the safe hold does not hold: hub at {rate:.4g} rad/s, held at "
                       f"{held:.4g} rad/s (beyond {HOLD_LOST:.0%})")

    def _command(self, torque: float, winch_rate: float) -> None:
        """To the drives (under self.lock), as they apply it (backend.command_delay_cycles)."""
        self.backend.command(torque, winch_rate)
        self.applied = (torque, winch_rate)

    def _fail(self, why: str) -> None:
        """An error of the rig: each axis's quick stop; the supervisor trips on the
        ERROR, reported at once."""
        self.problem = why
        self.get_logger().error(f"drives stopped: {why}")
        self._quick_stop()
        self.report()

    def _quick_stop(self) -> None:
        if self.backend is None:
            return
        try:
            with self.lock:  # never interleaved with a command to the drives
                self.backend.quick_stop()
        except SlingError as exc:
            self.get_logger().error(f"quick stop: {exc}")

    def _stop_safely(self, deadline: float | None = None) -> None:
        """The safe hold until the winch has stopped (or `deadline`, STOP_WAIT s from
        now by default), then both axes disabled."""
        if not self.cycling.is_set():
            return
        deadline = time.monotonic() + STOP_WAIT if deadline is None else deadline
        self.last_command = -math.inf  # commands no longer count: the hold takes over
        while time.monotonic() < deadline and self.cycling.is_set():
            latest = self.latest
            if (self.holding or self.problem) and latest is not None and \
                    abs(latest.state.length_rate) < WINCH_STOPPED:
                break
            time.sleep(self.dt)
        self.cycling.clear()
        if self.thread is not None:
            self.thread.join(timeout=1.0)
        try:
            self.backend.disable()
        except SlingError as exc:
            self.get_logger().error(f"disable: {exc}; quick stop")
            self._quick_stop()

    # commands
    def on_command(self, msg: JointState) -> None:
        try:
            self._take(msg)
        finally:
            self.offered.set()  # taken or refused: the wait before the start ends (_cycle)

    def _take(self, msg: JointState) -> None:
        if not self.cycling.is_set() or self.problem:
            return
        if self.commanders.foreign():
            self.foreign += 1
            return
        try:
            stamp_ns, torque, rate = convert.command_from_message(msg)
        except convert.MessageError as exc:
            self.rejected += 1
            self.get_logger().error(f"rejected: {exc}", throttle_duration_sec=1.0)
            return
        if not (math.isfinite(torque) and math.isfinite(rate)) or not self._answers(stamp_ns):
            self.rejected += 1
            return
        with self.lock:  # against the cycle thread's hold and a quick stop
            if self.problem:
                return
            self._command(torque, rate)
            self.last_command = time.monotonic()
            if not self.first_command.is_set():
                self.mission_start = stamp_ns * 1e-9  # the sample's time (monotonic s)
                self.first_command.set()
            if self.holding:
                self.holding = False
                self.hold.release()

    def _answers(self, stamp_ns: int) -> bool:
        """Does a command stamped `stamp_ns` answer a recent state (of the last
        command_timeout)? The first must answer the latest: the mission's clock starts
        there, and the node's SYNCs continue its period grid."""
        if self.first_command.is_set():
            return stamp_ns in self.current
        return bool(self.current) and stamp_ns == self.current[-1]

    # services: the operator's
    def _service(self, response, action: str, done: str):
        if self.backend is None:
            response.success, response.message = False, "not configured"
            return response
        try:
            getattr(self.backend, action)()
        except SlingError as exc:
            response.success, response.message = False, str(exc)
            return response
        if action == "enable" and self.problem:  # enabled again: the error is over,
            self.get_logger().warn(f"enabled again after: {self.problem}")
            self.monitor.reset()
            with self.lock:  # the node holds the sling until commands come
                self.problem = ""
                self.holding, self.last_command = True, -math.inf
                self.hold.release()
        response.success, response.message = True, done
        return response

    # diagnostics
    def report(self) -> None:
        array = DiagnosticArray()
        status = self.backend.status() if self.backend else {}
        for axis, st in status.items():
            level = DiagnosticStatus.OK if st.operating else DiagnosticStatus.WARN
            if st.faulted or st.heartbeat_age > self.rig.timing["heartbeat_timeout"]:
                level = DiagnosticStatus.ERROR
            array.status.append(convert.status(f"{self.get_name()}/{axis}", level, st.state, {
                "nmt": st.nmt, "mode": st.mode, "error_code": f"0x{st.error_code:04X}",
                "error_register": f"0x{st.error_register:02X}",
                "emcy": "; ".join(st.emcy) or "none", "heartbeat_age_s": f"{st.heartbeat_age:.3f}"}))
        level = DiagnosticStatus.ERROR if self.problem else (
            DiagnosticStatus.WARN if self.holding and self.cycling.is_set() else DiagnosticStatus.OK)
        message = self.problem or ("holding the sling (no valid command)" if self.holding
                                   and self.cycling.is_set() else "cycling" if
                                   self.cycling.is_set() else "idle")
        timing = {}
        if self.backend is not None and hasattr(self.backend, "command_latency"):
            lat = self.backend.command_latency
            timing = {f"sync_to_command_{q}_ms": f"{1e3 * lat.percentile(n):.4g}"
                      for q, n in (("p50", 50), ("p99", 99), ("max", 100))}
            timing.update({f"cycle_jitter_{q}_ms": f"{1e3 * self.jitter.percentile(n):.4g}"
                           for q, n in (("p50", 50), ("p99", 99), ("max", 100))})
            timing.update(cycles=self.backend.cycles, missed_cycles=self.backend.missed,
                          skipped_syncs=self.skipped_syncs,
                          heartbeat_gap_max_ms=f"{1e3 * self.backend.heartbeat_gap:.4g}")
        if self.backend is not None and self.backend.bus_errors is not None:
            timing.update(self.backend.bus_errors.values())
        array.status.append(convert.status(self.get_name(), level, message, {
            "published_states": self.published, names.WATCHDOG_EVENTS_KEY: self.watchdog_events,
            "rejected_commands": self.rejected, "foreign_commands": self.foreign, **timing}))
        self.commanders.refresh()
        self.diag_pub.publish(array)


def main(args: list[str] | None = None) -> int:
    return run_node(DriveNode, args)


if __name__ == "__main__":
    sys.exit(main())
