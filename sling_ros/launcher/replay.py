"""`sling replay --ros`: a recorded run's states answered by the controller node
itself, its executable in a process of its own on a ROS domain of its own, in
lockstep: each state waits for its command. The controller runs in drivers mode
with this process as its plant (the one node publishing states); the recorded
supervisor modes are published before the states they preceded, each
acknowledged before the next state goes out, by a node of the supervisor's name
that repeats the mode as the supervisor does (the controller obeys no other).
"""
from __future__ import annotations

import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

from ..core.controller import Answer, Command
from ..core.vocabulary import DRIVERS, MODE_RUN
from ..nodes import CONTROLLER, MODE_REPEAT, REALTIME_PRIORITY, REAL_TIME_FACTOR, SUPERVISOR
from .processes import RunError, graph_params, ros_domain, start_nodes, stop_nodes

STARTUP_TIMEOUT = 30.0  # s wall: the controller up, discovered and started
ANSWER_TIMEOUT = 2.0  # s wall for a command before the state counts as refused


class ControllerOverRos:
    """The controller node as `recording.replay.replay` drives a loop: `hear_mode`,
    `answer(sample)`."""

    def __init__(self, node, executor, state_pub, mode_pub):
        self.node, self.executor = node, executor
        self.state_pub, self.mode_pub = state_pub, mode_pub
        self.commands: dict[int, tuple[float, float]] = {}
        self.mode = MODE_RUN

    def repeat_mode(self) -> None:
        from std_msgs.msg import String
        self.mode_pub.publish(String(data=self.mode))

    def on_command(self, msg) -> None:
        from ..ros import convert
        try:
            stamp, torque, rate = convert.command_from_message(msg)
        except convert.MessageError:
            return
        self.commands[stamp] = (torque, rate)

    def hear_mode(self, mode: str) -> None:
        from rclpy.duration import Duration
        from std_msgs.msg import String
        self.mode = mode
        self.mode_pub.publish(String(data=mode))
        self.mode_pub.wait_for_all_acked(Duration(seconds=ANSWER_TIMEOUT))

    def answer(self, sample) -> Answer:
        from ..ros import convert
        self.state_pub.publish(convert.sample_message(sample))
        deadline = time.monotonic() + ANSWER_TIMEOUT
        while sample.stamp_ns not in self.commands:
            if time.monotonic() > deadline:
                return Answer(None, f"no command within {ANSWER_TIMEOUT:g} s")
            self.executor.spin_once(timeout_sec=0.01)
        torque, rate = self.commands.pop(sample.stamp_ns)
        return Answer(Command(torque, rate, "", float("nan")), None)


@contextmanager
def controller_over_ros(mission, params: dict):
    """The controller node of `mission`, with its own `params` (its block of a run's
    params.yaml) but in drivers mode and on the default scheduler, started and
    ready for states; stopped by its PID at the end."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    from ..ros import names, qos
    options = {k: v for k, v in params.items() if CONTROLLER.param(k) is not None}
    options.update({REALTIME_PRIORITY.name: 0.0})  # parameters are doubles
    rtf = options.pop(REAL_TIME_FACTOR.name, 1.0)
    options.pop("mode", None)
    with ros_domain(None) as domain, tempfile.TemporaryDirectory(prefix="sling-replay-") as tmp:
        path = Path(tmp) / "params.yaml"
        path.write_text(graph_params(mission, DRIVERS, rtf, options,
                                     specs=(CONTROLLER,)).text())
        procs = start_nodes((CONTROLLER,), path, domain, Path(tmp))
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain)
        node = rclpy.create_node("sling_replay", context=context)
        supervisor = rclpy.create_node(SUPERVISOR.name, context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        executor.add_node(supervisor)
        try:
            loop = ControllerOverRos(node, executor,
                                     node.create_publisher(JointState, names.STATE,
                                                           qos.stream(DRIVERS)),
                                     supervisor.create_publisher(String, names.SUPERVISOR_MODE,
                                                                 qos.LATCHED))
            supervisor.create_timer(MODE_REPEAT, loop.repeat_mode)
            commands = node.create_subscription(JointState, names.COMMAND, loop.on_command,
                                                qos.stream(DRIVERS))
            start = node.create_client(Trigger, names.START)
            deadline = time.monotonic() + STARTUP_TIMEOUT
            while not (loop.state_pub.get_subscription_count() and commands.get_publisher_count()
                       and loop.mode_pub.get_subscription_count() and start.service_is_ready()):
                if time.monotonic() > deadline or procs[0][1].poll() is not None:
                    log = (Path(tmp) / f"{CONTROLLER.executable}.log").read_text(errors="replace")
                    raise RunError(f"the controller node did not come up for the replay: "
                                   f"{log[-2000:]}")
                executor.spin_once(timeout_sec=0.05)
            while True:  # refused while discovery has not yet named this node: ask again
                future = start.call_async(Trigger.Request())
                executor.spin_until_future_complete(
                    future, timeout_sec=max(0.1, deadline - time.monotonic()))
                if future.done() and future.result().success:
                    break
                if time.monotonic() > deadline:
                    raise RunError("the controller refused the replay's start: "
                                   f"{future.result().message if future.done() else 'no answer'}")
                executor.spin_once(timeout_sec=0.1)
            yield loop
        finally:
            executor.shutdown()
            supervisor.destroy_node()
            node.destroy_node()
            rclpy.try_shutdown(context=context)
            stop_nodes(procs)
