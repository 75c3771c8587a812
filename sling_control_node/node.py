"""sling_control_node: one command per state message, from the core's
MissionController; announces phase changes; obeys the supervisor's mode
(hold: the safe hold, winch stopped and hub rate held, the schedule's clock
stopped; abort: the same, for good; after a stall of its own, the same hold until
the supervisor's next mode message says whether it tripped). Only the supervisor's
mode is obeyed, and in realtime and drivers modes only a supervisor heard within
supervisor_timeout: else the same hold, until its next mode. Works with the
simulator or with real drivers alike: time is the state's stamp, the command
answers it with the same stamp; in realtime and drivers modes it reads only the
latest state (qos.loop_input). It answers only states of increasing stamps, and
only while the plant alone publishes them (ros.guard): the simulator, or in
drivers mode the one node publishing states when the mission starts.
"""
from __future__ import annotations

import math
import sys
import time

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from sling_ros.core.controller import MissionController, StateAnswerer
from sling_ros.core.phases import Resolution, prepare
from sling_ros.core.simulate import warm_up
from sling_ros.core.timebase import nanoseconds
from sling_ros.core.vocabulary import DRIVERS, LOCKSTEP, WAITING
from sling_ros.nodes import CONTROLLER, SIM, SUPERVISOR
from sling_ros.ros import convert, names, qos
from sling_ros.ros.guard import PublisherGuard
from sling_ros.ros.params import declare_checked, declare_mission
from sling_ros.ros.runner import run_node

SPEC = CONTROLLER


class ControlNode(Node):
    def __init__(self):
        super().__init__(SPEC.name)
        self.mission = declare_mission(self)
        opts = declare_checked(self, SPEC.params)
        self.mode_of_run = mode = opts["mode"]
        setup = prepare(self.mission)
        controller = MissionController(setup, Resolution(opts["length_resolution"],
                                                         opts["rate_resolution"]))
        warm_up(setup)  # the compiled kernel loaded before the start, not on the clock
        self.started = False
        # A gap between answered states longer than the command timeout (in sim time)
        # means this controller stalled (or the plant did): the supervisor may have
        # tripped meanwhile, its hold not here yet. Hold until its next mode message.
        dt = self.mission.control_period
        gap = opts["command_timeout"] * opts["real_time_factor"] if opts["command_timeout"] \
            else 3.0 * dt
        self.loop = StateAnswerer(controller, nanoseconds(gap))
        # the supervisor: its mode heard (wall time) no longer ago than this, or hold
        self.supervisor_timeout = math.inf if mode == LOCKSTEP else opts["supervisor_timeout"]
        self.mode_heard = -math.inf  # time.monotonic() of the supervisor's last mode
        self.supervisor = PublisherGuard(self, names.SUPERVISOR_MODE, {SUPERVISOR.name})
        self.announced = None
        self.sent = 0  # commands published
        self.cmd_pub = self.create_publisher(JointState, names.COMMAND, qos.stream(mode))
        self.phase_pub = self.create_publisher(String, names.PHASE, qos.LATCHED)
        # The mode before the state (a hold applies to the state that came with it), both
        # on the hot path (ros.runner): answering the state is the lockstep's critical path.
        self.hot_path = (
            self.create_subscription(String, names.SUPERVISOR_MODE, self.on_mode, qos.LATCHED),
            self.create_subscription(JointState, names.STATE, self.on_state, qos.loop_input(mode)))
        self.create_service(Trigger, names.START, self.on_start)
        # the plant: the simulator, or in drivers mode the node publishing states at the start
        self.plant = PublisherGuard(self, names.STATE, None if mode == DRIVERS else {SIM.name})
        self.announce(WAITING)

    def announce(self, phase: str) -> None:
        if phase != self.announced:
            self.announced = phase
            self.phase_pub.publish(String(data=phase))
            self.get_logger().info(f"phase: {phase}")

    def on_start(self, request, response):
        if self.started:
            response.success, response.message = False, names.ALREADY_STARTED
            return response
        if self.mode_of_run == DRIVERS:
            plant = self.plant.expect_current()
            if len(plant) != 1 or self.plant.expected is None:
                response.success = False
                response.message = (f"the plant must be one node publishing {self.plant.topic}; "
                                    f"found: {', '.join(plant) or 'none'}")
                return response
        if self.plant.foreign():
            response.success, response.message = False, self.plant.describe()
            return response
        if self.mode_heard == -math.inf or not self.supervised():  # (discovery may not
            # have named it yet): nothing starts that the supervisor could not stop
            response.success, response.message = False, names.SUPERVISOR_UNHEARD
            return response
        response.success, response.message = True, "mission started"
        # The first command answers the next state, not one seen before the start: that
        # one may predate the recorder (and the supervisor) having matched the plant,
        # and the mission would start from a state missing from their account. The
        # simulator re-offers its state every 0.25 s; drivers stream theirs.
        self.started = True
        return response

    def on_mode(self, msg: String) -> None:
        if self.supervisor.foreign():  # none can be trusted: the loop holds (supervised)
            self.get_logger().error(f"mode ignored: {self.supervisor.describe()}",
                                    throttle_duration_sec=1.0)
            return
        self.mode_heard = time.monotonic()
        self.loop.hear_mode(msg.data)

    def supervised(self) -> bool:
        """Whether the supervisor can trip this loop: its mode topic its own, and its
        mode heard within supervisor_timeout."""
        return (time.monotonic() - self.mode_heard <= self.supervisor_timeout
                and not self.supervisor.foreign())

    def on_state(self, msg: JointState) -> None:
        if not self.started:
            return
        try:
            sample = convert.state_from_message(msg)
        except convert.MessageError as exc:
            self.get_logger().error(f"state ignored, no command sent: {exc}",
                                    throttle_duration_sec=1.0)
            return
        if self.plant.foreign():  # none can be trusted: no command (the plant's watchdog holds)
            self.get_logger().error(f"state ignored, no command sent: {self.plant.describe()}",
                                    throttle_duration_sec=1.0)
            return
        cmd, note = self.loop.answer(sample, self.supervised())
        if note:
            log = self.get_logger().warn if cmd else self.get_logger().error
            log(note, throttle_duration_sec=1.0)
        if cmd is None:
            return
        self.cmd_pub.publish(convert.command_message(msg.header.stamp, cmd.torque, cmd.winch_rate))
        self.sent += 1
        self.announce(cmd.phase)


def main(args: list[str] | None = None) -> int:
    return run_node(ControlNode, args)


if __name__ == "__main__":
    sys.exit(main())
