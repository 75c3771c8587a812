"""sling_control_node: one command per state message, from the core's
MissionController; announces phase changes; obeys the supervisor's mode
(hold: the safe hold, winch stopped and hub rate held, the schedule's clock
stopped; abort: the same, for good). Works with the simulator or with real drivers alike: time
is the state's stamp, the command answers it with the same stamp; in realtime
and drivers modes it reads only the latest state (qos.loop_input).
"""
from __future__ import annotations

import sys

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from sling_ros.core.controller import MissionController
from sling_ros.core.phases import prepare
from sling_ros.core.vocabulary import MODE_ABORT, MODE_HOLD, MODE_RUN, WAITING
from sling_ros.nodes import CONTROLLER
from sling_ros.ros import convert, names, qos
from sling_ros.ros.params import declare_checked, declare_mission
from sling_ros.ros.runner import run_node

SPEC = CONTROLLER


class ControlNode(Node):
    def __init__(self):
        super().__init__(SPEC.name)
        self.mission = declare_mission(self)
        mode = declare_checked(self, SPEC.params)["mode"]
        self.controller = MissionController(prepare(self.mission))
        self.started = False
        self.mode = MODE_RUN
        self.announced = None
        self.sent = 0  # commands published
        self.cmd_pub = self.create_publisher(JointState, names.COMMAND, qos.stream(mode))
        self.phase_pub = self.create_publisher(String, names.PHASE, qos.LATCHED)
        # The mode before the state (a hold applies to the state that came with it), both
        # on the hot path (ros.runner): answering the state is the lockstep's critical path.
        self.hot_subscriptions = (
            self.create_subscription(String, names.SUPERVISOR_MODE, self.on_mode, qos.LATCHED),
            self.create_subscription(JointState, names.STATE, self.on_state, qos.loop_input(mode)))
        self.create_service(Trigger, names.START, self.on_start)
        self.announce(WAITING)

    def announce(self, phase: str) -> None:
        if phase != self.announced:
            self.announced = phase
            self.phase_pub.publish(String(data=phase))
            self.get_logger().info(f"phase: {phase}")

    def on_start(self, request, response):
        response.success = not self.started
        response.message = "mission started" if not self.started else "already started"
        # The first command answers the next state, not one seen before the start: that
        # one may predate the recorder (and the supervisor) having matched the plant,
        # and the mission would start from a state missing from their account. The
        # simulator re-offers its state every 0.25 s; drivers stream theirs.
        self.started = True
        return response

    def on_mode(self, msg: String) -> None:
        self.mode = msg.data

    def on_state(self, msg: JointState) -> None:
        if not self.started:
            return
        try:
            sample = convert.state_from_message(msg)
        except convert.MessageError as exc:
            self.get_logger().error(f"state ignored, no command sent: {exc}",
                                    throttle_duration_sec=1.0)
            return
        ctrl, t = self.controller, sample.t
        if self.mode == MODE_ABORT:
            ctrl.abort(t)
        elif self.mode == MODE_HOLD:
            ctrl.hold(t)
        else:
            ctrl.resume(t)
        cmd = ctrl.command(t, sample.state)
        self.cmd_pub.publish(convert.command_message(msg.header.stamp, cmd.torque, cmd.winch_rate))
        self.sent += 1
        self.announce(cmd.phase)


def main(args: list[str] | None = None) -> int:
    return run_node(ControlNode, args)


if __name__ == "__main__":
    sys.exit(main())
