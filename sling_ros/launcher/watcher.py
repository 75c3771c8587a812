"""The graph watcher: an rclpy node of `sling run` on the run's domain that reads
what the graph says of itself (the supervisor's summary, mode and diagnostics,
the controller's phase, the recorder's counts), tells what the graph still lacks
before a start, starts the mission and waits for the recorder to drain."""
from __future__ import annotations

import json
import math
import os
import time
from collections import deque

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from std_srvs.srv import Trigger

from ..core.dynamics import SlingState
from ..core.vocabulary import OUTCOME_TRIPPED, WAITING
from ..nodes import CONTROLLER, DRIVE, RECORDER, SIM, SUPERVISOR
from ..ros import convert, names, qos

STATES_KEPT = 10_000  # the plant's latest states, to see that it holds


class GraphWatcher:
    """Watch the sling graph on ROS domain `domain` from a node of its own.

    Attributes: summary (the supervisor's last mission summary, a dict, or None),
    phase (the controller's), mode (the supervisor's, None until heard),
    sim_time (s, the supervisor's mission time), recorder (its last reports),
    simulator (its last report), states (after `watch_states`: the plant's latest
    states, with the wall time each arrived).
    """

    def __init__(self, domain: int, name: str = "sling_run", interrupt=lambda: None):
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # read when the context starts
        self.domain = domain
        self.interrupt = interrupt  # raises KeyboardInterrupt for a signal that has come
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.context)
        self.summary: dict | None = None
        self.phase, self.mode, self.sim_time = WAITING, None, 0.0
        self.recorder: dict[str, str] = {}  # its last diagnostics report
        self.simulator: dict[str, str] = {}
        self.drives: dict[str, str] = {}  # the drive node's last report (hil)
        self.supervisor: dict[str, str] = {}
        self.states: deque[tuple[float, SlingState]] = deque(maxlen=STATES_KEPT)
        node = self.node
        node.create_subscription(String, names.SUMMARY, self._on_summary, qos.LATCHED)
        node.create_subscription(String, names.PHASE, lambda m: setattr(self, "phase", m.data),
                                 qos.LATCHED)
        node.create_subscription(String, names.SUPERVISOR_MODE,
                                 lambda m: setattr(self, "mode", m.data), qos.LATCHED)
        node.create_subscription(DiagnosticArray, names.DIAGNOSTICS, self._on_diagnostics,
                                 qos.DIAGNOSTICS)
        self._start = node.create_client(Trigger, names.START)
        self._abort = node.create_client(Trigger, names.ABORT)
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(node)

    def close(self) -> None:
        self._executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def spin(self, timeout: float = 0.1) -> None:
        """Take what has arrived, waiting up to `timeout` s for it (then a signal that
        has come meanwhile is raised, outside rclpy)."""
        self._executor.spin_once(timeout_sec=timeout)
        self.interrupt()

    def _on_summary(self, msg) -> None:
        self.summary = json.loads(msg.data)

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if status.name.endswith(SUPERVISOR.name):
                self.supervisor = values
                try:
                    self.sim_time = float(values.get(names.SIM_TIME_KEY, "nan"))
                except ValueError:
                    self.sim_time = math.nan
            elif status.name.endswith(RECORDER.name):
                self.recorder = values
            elif status.name.endswith(SIM.name):
                self.simulator = values
            elif status.name.endswith(DRIVE.name):  # its own status, not its axes'
                self.drives = {"level": int.from_bytes(status.level, "little"),
                               "message": status.message, **values}

    def watch_states(self) -> None:
        """Keep the plant's states from now on (latest sample, best effort: watching
        never slows the plant down)."""
        def take(msg):
            try:
                self.states.append((time.monotonic(), convert.state_from_message(msg).state))
            except convert.MessageError:
                pass  # the supervisor counts and reports bad states
        self.node.create_subscription(JointState, names.STATE, take, qos.LATEST)

    def states_since(self, wall: float) -> list[SlingState]:
        return [s for arrived, s in self.states if arrived >= wall]

    @property
    def drives_error(self) -> str | None:
        """The drive node's ERROR in its last report (hil), or None."""
        error = int.from_bytes(DiagnosticStatus.ERROR, "little")
        return self.drives["message"] if self.drives.get("level") == error else None

    @property
    def finished(self) -> bool:
        """The supervisor has summarised the mission: complete or aborted, or tripped
        once the hold has taken effect."""
        s = self.summary
        return s is not None and (s["outcome"] != OUTCOME_TRIPPED or s["held"])

    def missing(self, ours: set[str], drivers: bool) -> list[str]:
        """What the graph still lacks before the mission may start. Endpoints are found
        by node name, as a shared domain (drivers mode) may hold other nodes' endpoints
        too; the plant is the simulator or, in drivers mode, any other node, which must
        publish the state reliably (the contract's QoS) for our subscriptions to match."""
        node = self.node
        state, command = (node.resolve_topic_name(t) for t in (names.STATE, names.COMMAND))
        pubs = {t: node.get_publishers_info_by_topic(t) for t in (state, command)}
        subs = {t: node.get_subscriptions_info_by_topic(t) for t in (state, command)}

        def has(infos, name: str) -> bool:
            return any(i.node_name == name for i in infos)
        checks = [(f"{CONTROLLER.name}'s start service", self._start.service_is_ready()),
                  (f"{SUPERVISOR.name}'s mode", self.mode is not None),
                  (f"{CONTROLLER.name} publishing {command}", has(pubs[command], CONTROLLER.name))]
        checks += [(f"{name} subscribing {state}", has(subs[state], name))
                   for name in (CONTROLLER.name, SUPERVISOR.name)]
        # matched, as the supervisor reports it: its account starts at the first command
        # and needs the states from there on
        checks += [(f"{SUPERVISOR.name} receiving {topic}",
                    int(self.supervisor.get(names.matched_publishers_key(topic), 0)) >= 1)
                   for topic in (command, state)]
        if RECORDER.name in ours:  # seen from its side: it records what it receives
            report = self.recorder
            checks += [(f"{RECORDER.name} receiving {command}",
                        int(report.get(names.matched_publishers_key(command), 0)) >= 1),
                       # a state recorded, not only the publisher matched: the plant's
                       # writer has matched the recorder too, so the first answered state
                       # cannot be published before it would reach the bag
                       (f"{RECORDER.name} recording {state}",
                        int(report.get(names.recorded_count_key(state), 0)) >= 1),
                       # the latched topics, whose writers may end before a late match:
                       # the supervisor's mode recorded, the summary's writer matched;
                       # and the telemetry, published from the first answered state on
                       (f"{RECORDER.name} recording {names.SUPERVISOR_MODE}",
                        int(report.get(names.recorded_count_key(names.SUPERVISOR_MODE), 0)) >= 1),
                       *((f"{RECORDER.name} receiving {topic}",
                          int(report.get(names.matched_publishers_key(topic), 0)) >= 1)
                         for topic in (names.SUMMARY, names.PHASE, names.TELEMETRY))]
        if drivers:  # the drivers: any node but ours, or our drive node (hil)
            known = (ours - {DRIVE.name}) | {node.get_name()}
            publishers = [i for i in pubs[state] if i.node_name not in known]
            reliable = [i for i in publishers
                        if i.qos_profile.reliability == ReliabilityPolicy.RELIABLE]
            found = "" if reliable or not publishers else (
                f" reliably (found best effort from {', '.join(i.node_name for i in publishers)})")
            checks += [(f"the motor drivers publishing {state}{found}", bool(reliable)),
                       (f"the motor drivers subscribing {command}",
                        any(i.node_name not in known for i in subs[command]))]
        else:
            checks += [(f"{SIM.name} publishing {state}", has(pubs[state], SIM.name)),
                       (f"{SIM.name} subscribing {command}", has(subs[command], SIM.name))]
        return [what for what, ok in checks if not ok]

    def start_mission(self, timeout: float = 10.0) -> tuple[bool | None, str]:
        """Call the controller's start service: (accepted, its message); None: no
        answer in time. Asked again while the controller has not heard the
        supervisor yet (discovery names a node 0.1-0.3 s after its topics)."""
        deadline = time.monotonic() + timeout
        while True:
            accepted, message = self._call(self._start, max(0.1, deadline - time.monotonic()))
            if message != names.SUPERVISOR_UNHEARD or time.monotonic() > deadline:
                return accepted, message
            self.spin(0.05)

    def abort_mission(self, timeout: float = 5.0) -> tuple[bool | None, str]:
        """Call the supervisor's abort service: (accepted, its message)."""
        return self._call(self._abort, timeout)

    def bring_up(self, name: str, deadline: float) -> str | None:
        """Take the lifecycle node `name` through configure and activate; what went
        wrong, if anything (its log says why a transition failed)."""
        client = self.node.create_client(ChangeState, f"/{name}/change_state")
        try:
            while not client.wait_for_service(timeout_sec=0.2):
                self.interrupt()
                if time.monotonic() > deadline:
                    return f"{name}'s lifecycle service did not appear"
            for transition, label in ((Transition.TRANSITION_CONFIGURE, "configure"),
                                      (Transition.TRANSITION_ACTIVATE, "activate")):
                ok, message = self._call(client, max(0.1, deadline - time.monotonic()),
                                         ChangeState.Request(transition=Transition(id=transition)))
                if not ok:
                    return f"{name} refused to {label} ({message or 'see its log'})"
            return None
        finally:
            self.node.destroy_client(client)

    def set_parameters(self, node: str, values: dict, timeout: float = 10.0) -> tuple[bool | None, str]:
        """Set parameters of `node` all at once (rcl_interfaces SetParametersAtomically):
        (True, ""), (False, the node's reason) when refused, or (None, why) when the
        node was not found or did not answer."""
        client = AsyncParameterClient(self.node, node)  # its clients end with the node
        if not client.wait_for_services(timeout_sec=timeout):
            return None, f"no node {node} on ROS domain {self.domain}"
        future = client.set_parameters_atomically(
            [Parameter(k, value=v) for k, v in values.items()])
        deadline = time.monotonic() + timeout
        while not future.done() and time.monotonic() < deadline:
            self.spin(0.05)
        if not future.done():
            return None, f"no answer from {node} within {timeout:g} s"
        result = future.result().result
        return result.successful, result.reason

    def _call(self, client, timeout: float, request=None) -> tuple[bool | None, str]:
        if not client.wait_for_service(timeout_sec=min(timeout, 1.0)):
            return False, "the service is not available"
        future = client.call_async(request or Trigger.Request())
        deadline = time.monotonic() + timeout
        while not future.done() and time.monotonic() < deadline:
            self.spin(0.05)
        if not future.done():
            return None, f"no answer within {timeout:g} s"  # it may still be carried out
        return future.result().success, getattr(future.result(), "message", "")
