"""One `main()` for every node: spin until SIGINT or SIGTERM, then end cleanly
with ROS still up.

rclpy's own signal handlers shut every context down at once, and a node whose
context is down can neither hear from its readers nor speak: messages it published
last, still unacknowledged, die with the process (measured: the recorder missed
the controller's last commands of a lockstep run). So a signal here only asks the
node to stop. The node then finishes (`before_exit`: the drive node's safe stop,
the recorder taking what has arrived), its publishers wait (bounded) until their
reliable readers hold everything, and only then is it destroyed."""
from __future__ import annotations

import faulthandler
import signal
import sys
import threading
import time
from contextlib import ExitStack
from typing import Callable

import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription
from rclpy.timer import Timer

from ..core.errors import SlingError
from ..core.vocabulary import LOCKSTEP
from ..nodes import REALTIME_PRIORITY, RUN_MODE
from ..scheduling import realtime

EXIT_BAD_CONFIG = 2
SPIN_SLICE = 0.05  # s: how soon a spinning node sees a signal
EXIT_WAIT = 6.0  # s for a node's own finish after a signal (the drive node's hold: 5 s)
# s more for its last messages to be acknowledged: a reader that missed some (stalled,
# its queue full) asks again at Fast DDS's next heartbeat, 3 s apart (measured: 1.5-4.5 s).
# A recorder stalled 3 s from mid-deployment had every node's ack 4.1-4.7 s into the
# stop, and more under a full suite's load (6 s lost the summary once): room for a
# reader still stalled 5 s into the stop, then a heartbeat.
ACK_WAIT = 10.0
DUMP_STACKS = signal.SIGUSR1  # `sling run` sends it to a node that ignored SIGINT, then kills it


class HotPathExecutor(SingleThreadedExecutor):
    """A single-threaded executor for a node on the loop's critical path.

    rclpy's executor rebuilds its wait set from every entity of the node (services,
    timers, QoS event handlers: some twenty) for each callback it runs: a turn costs
    ~0.8 ms of CPU (measured in a lockstep run), a third of the lockstep's step and
    most of a 1 kHz period. This one serves the node's `hot_path` itself (its stream
    subscriptions; the simulator's pacing timer; every topic the recorder records)
    from a wait set built once: every sample waiting, in order, then a due timer
    (so a simulator that ran late still integrates the command that has arrived,
    as offline). The same wait set holds the node's other subscriptions, timers
    and services; when one of them is ready, and at least every FULL_TURN s (QoS
    events, entities added since), the full executor takes a turn. It looks at
    `stop` at least every SPIN_SLICE s.
    """

    FULL_TURN = 1.0  # s wall

    def __init__(self, hot: Callable[[], tuple[Subscription | Timer, ...]], *, context=None):
        super().__init__(context=context)
        self.hot = hot  # asked again at each full turn: a node may add to its hot path

    def spin_until(self, stop: Callable[[], bool]) -> None:
        def go_on() -> bool:
            return not stop() and self._context.ok() and not self._is_shutdown
        while go_on():
            self._serve_hot_path(go_on)  # until something else is ready
            self.spin_once(timeout_sec=0.0)

    def _serve_hot_path(self, go_on: Callable[[], bool]) -> None:
        entities = self.hot()
        hot_subscriptions = [e for e in entities if isinstance(e, Subscription)]
        hot_timers = [e for e in entities if isinstance(e, Timer)]
        nodes = self.get_nodes()
        subscriptions = [*hot_subscriptions, *(s for n in nodes for s in n.subscriptions
                                               if s not in hot_subscriptions)]
        timers = [*hot_timers, *(t for n in nodes for t in n.timers if t not in hot_timers)]
        services = [s for n in nodes for s in n.services]
        hot = {e.handle.pointer for e in entities}
        end = time.monotonic() + self.FULL_TURN
        with ExitStack() as handles:
            for entity in (self._context, *subscriptions, *timers, *services):
                handles.enter_context(entity.handle)
            wait_set = _rclpy.WaitSet(len(subscriptions), 0, len(timers), 0, len(services), 0,
                                      self._context.handle)
            while go_on() and time.monotonic() < end:
                wait_set.clear_entities()
                for sub in subscriptions:
                    wait_set.add_subscription(sub.handle)
                for timer in timers:  # a cancelled one never wakes the wait
                    wait_set.add_timer(timer.handle)
                for service in services:
                    wait_set.add_service(service.handle)
                wait_set.wait(round(SPIN_SLICE * 1e9))
                for sub in hot_subscriptions:
                    with_info = sub._callback_type is Subscription.CallbackType.WithMessageInfo
                    # bounded: messages that keep coming (in lockstep an answer can be
                    # in before the callback returns) would keep this loop from `stop`
                    # and the other entities
                    while (taken := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
                        sub.callback(*(taken if with_info else taken[:1]))
                        if time.monotonic() >= end or not go_on():
                            return
                for timer in hot_timers:
                    if timer.handle.is_timer_ready():
                        timer.handle.call_timer()
                        timer.callback()
                if (wait_set.get_ready_entities("service")
                        or set(wait_set.get_ready_entities("subscription")) - hot
                        or set(wait_set.get_ready_entities("timer")) - hot):
                    return


def spin_until(executor: SingleThreadedExecutor, stop: Callable[[], bool]) -> None:
    """Spin `executor` until `stop()` or its context ends, looking at `stop` at least
    every SPIN_SLICE s."""
    if isinstance(executor, HotPathExecutor):
        executor.spin_until(stop)
        return
    while not stop() and executor.context.ok():
        executor.spin_once(timeout_sec=SPIN_SLICE)


def run_node(make: Callable[[], Node], args: list[str] | None = None) -> int:
    """Make the node and spin it until SIGINT or SIGTERM (exit 0) or a configuration
    error (exit 2). A node with `hot_path` (a tuple of subscriptions and timers) spins
    on a HotPathExecutor; one with `before_exit(executor, deadline)` finishes there."""
    faulthandler.register(DUMP_STACKS, all_threads=True)  # every thread's stack to stderr
    stopping = threading.Event()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopping.set())
    node = None
    try:
        node = make()
        prioritise(node)
        hot = hasattr(node, "hot_path")
        executor = HotPathExecutor(lambda: node.hot_path) if hot else SingleThreadedExecutor()
        executor.add_node(node)
        spin_until(executor, stopping.is_set)
        if hasattr(node, "before_exit"):
            node.before_exit(executor, time.monotonic() + EXIT_WAIT)
        began = time.monotonic()
        undelivered = deliver(node, began + ACK_WAIT)
        if undelivered:
            node.get_logger().warning(f"ended with {', '.join(undelivered)} not acknowledged "
                                      f"by every reader within {ACK_WAIT:g} s")
        elif time.monotonic() - began > 1.0:  # a reader stalled or behind
            node.get_logger().info(f"every reader acknowledged the last messages after "
                                   f"{time.monotonic() - began:.2g} s")
    except SlingError as exc:  # configuration rejected at start-up
        name = node.get_name() if node else (sys.argv[0].rsplit("/", 1)[-1])
        print(f"{name}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_CONFIG
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def prioritise(node: Node) -> None:
    """A node that declares REALTIME_PRIORITY and keeps wall time (no RUN_MODE
    parameter, or one other than lockstep) puts its process under SCHED_FIFO."""
    if not node.has_parameter(REALTIME_PRIORITY.name):
        return
    priority = int(node.get_parameter(REALTIME_PRIORITY.name).value)
    lockstep = (node.has_parameter(RUN_MODE.name)
                and node.get_parameter(RUN_MODE.name).value == LOCKSTEP)
    if priority and not lockstep:
        refused = realtime(priority)
        if refused:
            node.get_logger().warning(f"{refused}: the default scheduler, so other load on "
                                      "this host can delay the loop")
        else:
            node.get_logger().info(f"threads under SCHED_FIFO, priority {priority}")


def deliver(node: Node, deadline: float) -> list[str]:
    """Wait until every reliable reader has acknowledged what `node` published, or
    `deadline` (time.monotonic()) passes: the topics some reader has not acknowledged
    by then. (A reader that died unseen is waited for until the deadline.)"""
    undelivered = []
    for publisher in list(node.publishers):
        left = Duration(nanoseconds=max(0, round((deadline - time.monotonic()) * 1e9)))
        if not publisher.wait_for_all_acked(left):
            undelivered.append(publisher.topic_name)
    return undelivered
