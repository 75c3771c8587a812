"""The nodes in one process, over real DDS on a domain of their own: the
interface contract in msg_docs, start-up rejection of bad parameters, and the
simulator's handling of bad commands."""
from __future__ import annotations

import importlib
import json
import math
import os
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState

from sling_ros.launcher.processes import graph_params as launcher_params, ros_domain
from sling_ros.core.config import SCHEMA
from sling_ros.core.errors import ConfigError
from sling_ros.nodes import CONTROLLER, DRIVE, NODES, RECORDER, SIM, SUPERVISOR
from sling_ros.ros import convert, names, qos
from sling_recorder_node.node import RecorderNode
from sling_supervisor_node.node import SupervisorNode
from sling_control_node.node import ControlNode
from sling_sim_node.node import SimNode
from tests.conftest import CONFIG, ROOT, mission

DOCS = ROOT / "msg_docs" / "interfaces.md"


def node_class(spec):
    """The rclpy Node class a node package's `node` module defines (its main runs it)."""
    module = importlib.import_module(spec.entry.split(":")[0])
    (cls,) = [c for c in vars(module).values() if isinstance(c, type) and issubclass(c, Node)
              and c.__module__ == module.__name__]
    return cls


NODE_CLASSES = {spec.name: node_class(spec) for spec in NODES}  # the node list's, every one


@pytest.fixture
def ros(tmp_path):
    """rclpy on a ROS domain no other run holds; `start(params)` inits with a params file."""
    with ros_domain(None) as domain:
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

        def start(params):
            path = tmp_path / "params.yaml"
            path.write_text(params.text())
            rclpy.init(args=["--ros-args", "--params-file", str(path)])
        yield start
        rclpy.try_shutdown()


def graph_params(bag=None, **changes):
    """Every node's parameters for the lab mission (the recorder writes to `bag`)."""
    params = launcher_params(mission("lab_ideal", **changes), "lockstep", bag=bag)
    params.nodes[DRIVE.name]["rig"] = str(CONFIG / "drives" / "cia402_emulated.yaml")
    return params


def documented_table(section: str) -> list[list[str]]:
    text = DOCS.read_text().split(f"## {section}", 1)[1].split("\n## ", 1)[0]
    return [[c.strip().strip("`") for c in line.split("|")[1:-1]]
            for line in text.splitlines() if line.startswith("| `")]


def test_msg_docs_names_exactly_what_the_nodes_declare(ros, tmp_path):
    ros(graph_params(tmp_path / "bag"))
    nodes = [cls() for cls in NODE_CLASSES.values()]
    try:
        topics = {e.topic_name for n in nodes for e in (*n.publishers, *n.subscriptions)
                  } - {"/parameter_events", "/rosout"}  # every node's infrastructure
        topics = {t for t in topics  # and the lifecycle's (/sling_drive/transition_event)
                  if not any(t.startswith(f"/{n.get_name()}/") for n in nodes)}
        services = {n.resolve_service_name(s.srv_name) for n in nodes for s in n.services}
        services = {s for s in services
                    if not any(s.startswith(f"/{n.get_name()}/") for n in nodes)}  # parameters
        params = {(n.get_name(), p) for n in nodes for p in n._parameters
                  if p not in ("use_sim_time", "start_type_description_service")}  # rclpy's own
    finally:
        for n in nodes:
            n.destroy_node()
    assert topics == {row[0] for row in documented_table("Topics") if row[0].startswith("/")}
    assert topics == {"/" + t.lstrip("/") for t in names.TOPICS}
    assert services == {row[0] for row in documented_table("Services (std_srvs/Trigger)")}
    assert services == {"/" + s for s in names.SERVICES}
    mission_keys = {p.name for p in SCHEMA}
    node_rows = documented_table("Parameters")
    assert {(r[0], r[1]) for r in node_rows} | {(n, k) for n in NODE_CLASSES for k in mission_keys} \
        == params
    specs = {spec.name: {p.name: p for p in spec.params} for spec in NODES}
    for node, name, kind, unit, default, allowed, runtime, meaning in node_rows:
        p = specs[node][name]
        assert (unit, allowed, meaning) == (p.unit or "—", p.range_text(), p.description)
        assert runtime == ("yes" if p.runtime else "—"), name
        assert kind == ("string" if p.kind is str else "double")


def test_msg_docs_list_the_telemetry_fields_in_their_order():
    from sling_ros.core.supervision import TELEMETRY
    text = DOCS.read_text().split("## Telemetry", 1)[1].split("\n## ", 1)[0]
    rows = [[c.strip().strip("`") for c in line.split("|")[1:-1]] for line in text.splitlines()
            if line.startswith("| ") and line.split("|")[1].strip().isdigit()]
    assert [(int(i), field) for i, field, _ in rows] == list(enumerate(TELEMETRY))


@pytest.mark.parametrize("changes,words", [
    ({"payload_mass": -1.0}, ["payload_mass", "-1"]),
    ({"payload_mass": 0.0}, ["payload_mass = 0", "(0, .inf)"]),
    ({"beta": 1.5}, ["beta", "1.5"]),
    ({"payload_mass": math.nan}, ["payload_mass", "nan"]),
])
def test_a_bad_parameter_stops_every_node_at_start_up(ros, changes, words):
    params = graph_params()
    params.mission.update(changes)
    ros(params)
    for cls in NODE_CLASSES.values():
        with pytest.raises(ConfigError) as err:
            cls()
        for w in words:
            assert w in str(err.value), str(err.value)


def test_the_simulator_refuses_a_delay_declared_for_a_rig(ros):
    """command_delay is a rig's latency: the simulator, which applies each command at
    once, cannot play that rig (the controller would lead a delay that is not there)."""
    ros(graph_params(command_delay=2))
    with pytest.raises(ConfigError, match="command_delay = 2: the simulator applies"):
        SimNode()


def test_a_bad_node_parameter_names_itself(ros):
    params = graph_params()
    params.nodes["sling_sim"]["mode"] = "warp"
    params.nodes["sling_supervisor"]["tension_trip"] = -3.0
    ros(params)
    with pytest.raises(ConfigError, match="mode"):
        SimNode()
    with pytest.raises(ConfigError, match="tension_trip"):
        SupervisorNode()


class Probe(Node):
    """A stand-in controller (by its name: the simulator obeys only the controller):
    sends chosen commands, records the states it gets."""

    def __init__(self):
        super().__init__(CONTROLLER.name)
        self.states: list[JointState] = []
        self.pub = self.create_publisher(JointState, names.COMMAND, qos.STREAM)
        self.create_subscription(JointState, names.STATE, self.states.append, qos.STREAM)


def spin_until(executor, condition, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        executor.spin_once(timeout_sec=0.05)


def test_simulator_rejects_nan_and_steps_on_the_answering_command(ros):
    ros(graph_params(torque_limit=0.1))
    sim, probe = SimNode(), Probe()
    ex = SingleThreadedExecutor()
    ex.add_node(sim)
    ex.add_node(probe)
    try:
        spin_until(ex, lambda: probe.states)  # discovery; the sim re-offers its state
        first = probe.states[-1]
        before = (sim.k, sim.plant.state)
        probe.pub.publish(convert.command_message(first.header.stamp, math.nan, 0.1))
        probe.pub.publish(convert.command_message(first.header.stamp, 0.01, math.inf))
        spin_until(ex, lambda: sim.rejected == 2)
        assert (sim.k, sim.plant.state) == before  # never integrated
        stale = convert.stamp(-1.0)
        probe.pub.publish(convert.command_message(stale, 0.01, 0.0))  # answers no state of ours
        probe.pub.publish(convert.command_message(first.header.stamp, 1e3, 0.0))  # clamped
        spin_until(ex, lambda: sim.k == 1)
        assert sim.clamped == 1 and sim.plant.measure().torque == 0.1  # torque_limit
        spin_until(ex, lambda: convert.state_from_message(probe.states[-1]).t == 0.01)
        sample = convert.state_from_message(probe.states[-1])
        assert sample.torque == 0.1 and sample.state.theta_dot > 0.0
    finally:
        sim.destroy_node()
        probe.destroy_node()


class Operator(Node):
    """What an operator's tools see and do: diagnostics, phase, services."""

    def __init__(self):
        super().__init__("operator")
        from diagnostic_msgs.msg import DiagnosticArray
        from std_msgs.msg import String
        from std_srvs.srv import Trigger
        self.diag: dict[str, object] = {}
        self.phase = None
        self.create_subscription(DiagnosticArray, names.DIAGNOSTICS, self.on_diag, qos.DIAGNOSTICS)
        self.create_subscription(String, names.PHASE, lambda m: setattr(self, "phase", m.data),
                                 qos.LATCHED)
        self.phase_pub = self.create_publisher(String, names.PHASE, qos.LATCHED)
        self.triggers = {n: self.create_client(Trigger, n) for n in names.SERVICES}
        self.Trigger = Trigger

    def on_diag(self, msg):
        for st in msg.status:
            self.diag[st.name] = st

    def call(self, executor, service, timeout: float = 10.0):
        """The service's answer; a start asked again while the controller has not yet
        heard the supervisor (as `sling run` asks)."""
        deadline = time.monotonic() + timeout
        while True:
            future = self.triggers[service].call_async(self.Trigger.Request())
            spin_until(executor, future.done)
            result = future.result()
            if result.message != names.SUPERVISOR_UNHEARD or time.monotonic() > deadline:
                return result
            executor.spin_once(timeout_sec=0.05)


def supervisor_status(op):
    return next((st for name, st in op.diag.items() if name.endswith("sling_supervisor")), None)


def test_hold_resume_abort_through_the_services(ros):
    from diagnostic_msgs.msg import DiagnosticStatus
    ros(graph_params())
    sim, ctrl, sup, op = SimNode(), ControlNode(), SupervisorNode(), Operator()
    ex = SingleThreadedExecutor()
    for n in (sim, ctrl, sup, op):
        ex.add_node(n)
    try:
        spin_until(ex, lambda: all(c.service_is_ready() for c in op.triggers.values()))
        assert op.call(ex, names.START).success
        spin_until(ex, lambda: sim.plant.state.length > 0.2)  # deploying
        assert op.call(ex, names.HOLD).success
        spin_until(ex, lambda: sup.hold_confirmed)
        spin_until(ex, lambda: sim.plant.state.length_rate == 0.0)  # the reel has braked
        k, length, rate = sim.k, sim.plant.state.length, sim.plant.state.theta_dot
        spin_until(ex, lambda: sim.k > k + 20)  # lockstep goes on, the sling stays held:
        assert sim.plant.state.length == length  # the winch stopped, the hub still turning
        assert sim.plant.state.theta_dot == pytest.approx(rate, rel=1e-3) and rate > 2.9
        spin_until(ex, lambda: supervisor_status(op) is not None
                   and supervisor_status(op).message == "held")
        assert supervisor_status(op).level == DiagnosticStatus.WARN
        assert op.call(ex, names.RESUME).success
        spin_until(ex, lambda: sim.plant.state.length > length)  # the schedule goes on
        assert op.call(ex, names.ABORT).success
        spin_until(ex, lambda: op.phase == "aborted")
        assert not op.call(ex, names.RESUME).success  # an abort is final
        spin_until(ex, lambda: sup.summary_sent)
        spin_until(ex, lambda: sim.plant.state.length_rate == 0.0)  # the reel has braked
        k, state = sim.k, sim.plant.state
        spin_until(ex, lambda: sim.k > k + 5)
        assert sim.plant.state.length == state.length
        assert sim.plant.state.theta_dot == pytest.approx(state.theta_dot, rel=1e-3)
    finally:
        for n in (sim, ctrl, sup, op):
            n.destroy_node()


def test_supervisor_flags_phase_disagreement_and_stale_state(ros):
    from diagnostic_msgs.msg import DiagnosticStatus
    from std_msgs.msg import String
    params = launcher_params(mission("paper_fig6"), "lockstep")  # a long deployment
    params.nodes["sling_supervisor"]["stale_timeout"] = 0.5
    ros(params)
    sim, ctrl, sup, op = SimNode(), ControlNode(), SupervisorNode(), Operator()
    ex = SingleThreadedExecutor()
    for n in (sim, ctrl, sup, op):
        ex.add_node(n)
    try:
        spin_until(ex, lambda: op.triggers[names.START].service_is_ready())
        assert op.call(ex, names.START).success
        spin_until(ex, lambda: sup.tracker.phase == sup.controller_phase == "deployment")
        op.phase_pub.publish(String(data="initial_spin"))  # as if the controller were wrong
        spin_until(ex, lambda: supervisor_status(op) is not None
                   and "phase disagreement" in supervisor_status(op).message)
        assert supervisor_status(op).level == DiagnosticStatus.WARN
        stream = {kv.key: float(kv.value) for kv in supervisor_status(op).values
                  if kv.key in ("state_rate_hz", "state_age_s")}
        assert stream["state_rate_hz"] > 10.0 and stream["state_age_s"] < 0.5  # flowing
        ex.remove_node(sim)  # the state stops
        sim.destroy_node()
        spin_until(ex, lambda: supervisor_status(op).level == DiagnosticStatus.STALE)
        first = supervisor_status(op)  # its rate counts the states before the silence
        spin_until(ex, lambda: supervisor_status(op) is not first)  # a report's period silent
        assert supervisor_status(op).message.startswith("plant silent: no new state for ")
        stream = {kv.key: float(kv.value) for kv in supervisor_status(op).values
                  if kv.key in ("state_rate_hz", "state_age_s")}
        assert stream["state_rate_hz"] == 0.0 and stream["state_age_s"] > 0.5  # stale_timeout
    finally:
        for n in (ctrl, sup, op):
            n.destroy_node()


def read_bag(path):
    from rosbags.highlevel import AnyReader

    from sling_ros.recording.bag import TYPESTORE
    with AnyReader([Path(path)], default_typestore=TYPESTORE) as reader:
        return [(c.topic, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]


def test_recorder_has_every_message_of_a_lockstep_mission(ros, tmp_path):
    ros(graph_params(tmp_path / "bag"))
    sim, ctrl, sup, rec, op = SimNode(), ControlNode(), SupervisorNode(), RecorderNode(), Operator()
    ex = SingleThreadedExecutor()
    for n in (sim, ctrl, sup, rec, op):
        ex.add_node(n)
    try:
        spin_until(ex, lambda: op.triggers[names.START].service_is_ready()
                   and rec.bag.counts["/sling/joint_states"] > 0)
        topics = ["/" + t.lstrip("/") for t in names.TOPICS]
        advertised = {t: str(info.topic_type_hash) for t in topics
                      for info in rec.get_publishers_info_by_topic(t)[:1]}
        # states offered before the recorder was discovered reached nobody
        unheard = sim.published - rec.bag.counts["/sling/joint_states"]
        assert op.call(ex, names.START).success
        spin_until(ex, lambda: sup.summary_sent, timeout=60.0)
        for node in (ctrl, sim):  # the graph stops; what was sent must all be in the bag
            ex.remove_node(node)
        spin_until(ex, lambda: rec.bag.counts["/sling/joint_states"] == sim.published - unheard
                   and rec.bag.counts["/sling/joint_commands"] == ctrl.sent
                   and rec.bag.counts["/sling/mission_summary"] == 1
                   and rec.bag.counts["/sling/telemetry"] == sup.measured.samples)
    finally:
        for n in (sim, ctrl, sup, rec, op):
            n.destroy_node()  # the recorder closes its bag
    messages = read_bag(tmp_path / "bag")
    states = [m for topic, _, m in messages if topic == "/sling/joint_states"]
    commands = [m for topic, _, m in messages if topic == "/sling/joint_commands"]
    assert len(states) == sim.published - unheard and len(commands) == ctrl.sent
    dt = sim.dt
    stamps = sorted({convert.stamp_ns(m.header.stamp) / 1e9 for m in states})
    assert stamps == [pytest.approx(sim.t0 + i * dt, abs=1e-9) for i in range(len(stamps))]
    assert len(stamps) == sim.k + 1  # every step, no gaps
    assert list(states[-1].name) == list(names.STATE_JOINTS)
    summaries = [m.data for topic, _, m in messages if topic == "/sling/mission_summary"]
    assert summaries and '"outcome": "complete"' in summaries[-1]
    # one telemetry message per state of the mission, stamped as it, derived from it
    telemetry = [convert.telemetry_from_message(m) for topic, _, m in messages
                 if topic == "/sling/telemetry"]
    by_stamp = {convert.stamp_ns(m.header.stamp): m for m in states}
    first = min(convert.stamp_ns(m.header.stamp) for m in commands)
    assert [ns for ns, _ in telemetry] == sorted(ns for ns in by_stamp if ns >= first)
    for ns, fields in telemetry:
        state = by_stamp[ns]
        assert fields["power_W"] == state.effort[0] * state.velocity[0]
        assert fields["tether_angle_error_rad"] == pytest.approx(
            state.position[2] - fields["tether_angle_nominal_rad"], abs=1e-12)
    summary = json.loads(summaries[-1])
    last = telemetry[-1][1]
    assert last["input_energy_J"] == pytest.approx(summary["input_energy_J"], rel=1e-12)
    assert last["braking_energy_J"] == pytest.approx(summary["tether_braking_energy_J"], rel=1e-12)
    assert last["tension_nominal_N"] == summary["nominal_tension_N"]
    # the latency of the newest answered state: the first is answered before the
    # supervisor's account (and its timing) starts, so known from the third state on
    assert all(math.isfinite(f["latency_s"]) for _, f in telemetry[2:])
    assert max(f["tracking_error"] for _, f in telemetry) < 0.01  # lockstep follows the prediction
    import yaml
    meta = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    from sling_ros.recording.bag import MISSION_KEY
    assert MISSION_KEY in info["custom_data"]
    qos_of = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
              for t in info["topics_with_message_count"]}
    hashes = {t["topic_metadata"]["name"]: t["topic_metadata"]["type_description_hash"]
              for t in info["topics_with_message_count"]}
    # the bag's type hashes are the ones the publishers advertise (what rosbag2 checks)
    assert len(advertised) >= 5 and all(hashes[t] == h for t, h in advertised.items())
    assert qos_of["/sling/joint_states"][0]["history"] == "keep_all"
    from tests.rosbag2_format import check_bag
    assert len(check_bag(tmp_path / "bag")) == len(messages)
    assert qos_of["/sling/phase"][0]["durability"] == "transient_local"


class StreamingDrivers(Node):
    """A stand-in for motor drivers: a plant stepped on a wall-clock timer from power-on,
    whether or not anyone commands it, each command held until the next, every state
    stamped on its own clock (here from an epoch-like origin)."""

    ORIGIN = 1.7e9  # s

    def __init__(self, ms, vel_limit: float = math.inf):
        from sling_ros.core.phases import prepare
        super().__init__("rig_drivers")
        self.ms, self.plant = ms, prepare(ms).plant()
        self.dt, self.k, self.command = ms.control_period, 0, (0.0, 0.0)
        self.vel_limit = vel_limit  # rad/s: the hub drive's own speed limit
        self.stamps: list[float] = []
        self.commands: list[float] = []  # the stamps they answer
        self.pub = self.create_publisher(JointState, names.STATE, qos.STREAM)
        self.create_subscription(JointState, names.COMMAND, self.on_command, qos.STREAM)
        self.create_timer(self.dt, self.tick)

    def on_command(self, msg):
        stamp, torque, winch_rate = convert.command_from_message(msg)
        self.commands.append(stamp / 1e9)
        self.command = (torque, winch_rate)

    def tick(self):
        if self.stamps:
            self.plant.step(self.dt, *self.limited(*self.command))
            self.k += 1
        t = self.ORIGIN + self.k * self.dt
        self.stamps.append(t)
        self.pub.publish(convert.state_message(t, self.plant.measure()))

    def limited(self, torque: float, winch_rate: float) -> tuple[float, float]:
        """The command as a drive with a speed limit applies it (as ODrive's vel_limit
        in torque control): the torque cut to what closes half the hub's gap to the
        limit in a period, whatever the controller asks."""
        from sling_ros.core.laws import system_inertia
        s, ms = self.plant.state, self.ms
        inertia = system_inertia(ms.hub_inertia, ms.payload_mass, ms.hub_radius, s.length, s.phi)
        return min(torque, 0.5 * inertia * (self.vel_limit - s.theta_dot) / self.dt), winch_rate


STATE_TOPIC = "/" + names.STATE.lstrip("/")  # as the recorder resolves it


def recorded_from(recorder, drivers) -> list[int]:
    """[the drivers' tick of the first state the recorder writes], once it does:
    the states before it were sent before the recorder had matched the drivers."""
    from rclpy.serialization import deserialize_message
    first: list[int] = []
    write = recorder.bag.write

    def spy(topic, t_ns, raw):
        if topic == STATE_TOPIC and not first:
            stamp = convert.stamp_ns(deserialize_message(raw, JointState).header.stamp) / 1e9
            first.append(round((stamp - drivers.ORIGIN) / drivers.dt))
        write(topic, t_ns, raw)
    recorder.bag.write = spy
    return first


def test_a_mission_on_streaming_drivers_starts_at_the_first_command(ros, tmp_path):
    """Drivers publish states before the start; the supervisor's account and the
    report begin with the state the controller's first command answers."""
    from sling_ros.cli.report import mission_samples
    from sling_ros.core.phases import prepare
    ms = mission("lab_ideal")
    params = launcher_params(ms, "drivers", bag=tmp_path / "bag",
                             specs=[s for s in NODES if s is not SIM])
    ros(params)
    drivers, ctrl, sup, rec, op = (StreamingDrivers(ms), ControlNode(), SupervisorNode(),
                                   RecorderNode(), Operator())
    ex = SingleThreadedExecutor()
    for n in (drivers, ctrl, sup, rec, op):
        ex.add_node(n)
    first = recorded_from(rec, drivers)
    try:
        spin_until(ex, lambda: op.triggers[names.START].service_is_ready()
                   and sup.start.waiting > 30)  # states have streamed for a while
        assert not sup.measured.samples
        assert op.call(ex, names.START).success
        spin_until(ex, lambda: len(drivers.commands) > 50 and sup.measured.samples > 50)
        ex.remove_node(drivers)  # the states stop; the recorder takes what was sent
        spin_until(ex, lambda: first
                   and rec.bag.counts[STATE_TOPIC] == len(drivers.stamps) - first[0])
    finally:
        for n in (drivers, ctrl, sup, rec, op):
            n.destroy_node()  # the recorder closes its bag
    start = drivers.commands[0]
    assert start > drivers.stamps[0] + 20 * drivers.dt  # the drivers ran before the start
    assert ctrl.loop.controller.transitions[0][1] == pytest.approx(start, abs=1e-6)  # stamps
    # the supervisor's and the report's account: mission time from the answered state
    t0 = prepare(ms).initial.time
    assert sup.measured.first[0] == pytest.approx(t0, abs=1e-6)
    assert sup.tracker.transitions[0][1] == pytest.approx(t0, abs=1e-6)
    assert sup.sim_time == pytest.approx(t0 + (sup.measured.samples - 1) * drivers.dt, abs=1e-6)
    _, _, samples, _ = mission_samples(tmp_path / "bag")
    assert samples[0].t == sup.measured.first[0]  # the report starts where the supervisor did
    assert len(samples) >= sup.measured.samples


@contextmanager
def on_streaming_drivers(ros, ms, vel_limit: float = math.inf, **supervisor_params):
    """(drivers, controller, supervisor, operator, executor) of a drivers-mode graph
    on StreamingDrivers, their states streaming, the mission not yet started."""
    params = launcher_params(ms, "drivers", specs=[s for s in NODES if s not in (SIM, RECORDER)])
    params.nodes[SUPERVISOR.name].update(supervisor_params)
    ros(params)
    nodes = drivers, ctrl, sup, op = StreamingDrivers(ms, vel_limit=vel_limit), ControlNode(), \
        SupervisorNode(), Operator()
    ex = SingleThreadedExecutor()
    for n in nodes:
        ex.add_node(n)
    try:
        spin_until(ex, lambda: op.triggers[names.START].service_is_ready()
                   and sup.start.waiting > 5)
        yield (*nodes, ex)
    finally:
        for n in nodes:
            n.destroy_node()


def test_drivers_that_stop_after_a_silent_controller_tripped_are_lost(ros):
    """Outside lockstep a plant with no new state is lost even while its last state
    is unanswered: the controller went silent (a trip), then the drivers stopped,
    and the trip's hold would wait on a plant that is gone."""
    with on_streaming_drivers(ros, mission("lab_ideal"), stale_timeout=0.5) as (
            drivers, ctrl, sup, op, ex):
        assert op.call(ex, names.START).success
        spin_until(ex, lambda: len(drivers.commands) > 20)
        ex.remove_node(ctrl)  # the controller falls silent, the drivers go on
        spin_until(ex, lambda: sup.protection.tripped_at is not None)
        assert any(e["event"].startswith("trip: controller silent") for e in sup.events), sup.events
        ex.remove_node(drivers)  # then the drivers stop: their last state unanswered
        stopped = time.monotonic()
        assert sup.timing.silent_for(stopped) > 0.0
        spin_until(ex, lambda: sup.summary_sent, timeout=5.0)
        assert sup.lost.startswith("plant silent: no new state for ")
        assert time.monotonic() - stopped < 0.5 + 1.0  # stale_timeout, and the spin's slack


def test_a_hub_held_short_of_its_rate_trips_the_mission_as_an_overrun(ros):
    """A hub drive whose own speed limit is set at 2.99 rad/s, under the 3 rad/s the
    spin-up ends at: the hub never reaches the deployment rate, whatever torque the
    controller asks and however late its commands come (a hub held short by the
    model instead, offline: tests/unit/test_robustness.py). With the tracking
    envelope off (a hub held short of its rate can be within it), the supervisor
    trips the mission where the offline run stops, 3 x its plan + 100 periods,
    naming where the sling stood, and holds it: the hub turning, the winch still."""
    from sling_ros.core.phases import prepare
    from sling_ros.core.timebase import run_time_limit
    ms = mission("lab_tabletop", final_length=0.2)
    setup = prepare(ms)
    limit = run_time_limit(setup.plan.mission_time, ms.control_period)
    vel_limit = 2.99
    assert vel_limit < ms.deploy_start_rate
    # (one executor for the whole graph: a 30 ms hiccup is not this test's silent controller)
    with on_streaming_drivers(ros, ms, vel_limit=vel_limit, max_tracking_error=math.inf,
                              command_timeout=0.5) as (drivers, ctrl, sup, op, ex):
        assert op.call(ex, names.START).success
        try:
            spin_until(ex, lambda: sup.protection.tripped_at is not None, timeout=limit + 20.0)
        except AssertionError:
            pytest.fail(f"no trip by {sup.sim_time:.6g} s: {sup.events}")
        spin_until(ex, lambda: ctrl.loop.controller.held)
        held = drivers.plant.state
    trips = [e for e in sup.events if e["event"].startswith("trip")]
    assert trips[0]["event"].startswith("trip: mission overrun: "), sup.events
    assert "in initial_spin with the hub at 2.99 of 6 rad/s" in trips[0]["event"], trips
    t0 = setup.initial.time
    assert t0 + limit < trips[0]["t_s"] <= t0 + limit + 2 * ms.control_period
    assert sup.judged()[0] == "tripped"
    assert held.theta_dot == pytest.approx(vel_limit, rel=1e-6)
    assert held.length_rate == 0.0 and held.length == ms.initial_length


def test_drives_stopped_before_the_start_trip_the_mission_as_it_starts(ros):
    """The drive node's ERROR before the start (the drives stopped, their state no
    longer the mission's initial one) trips the mission at its first state, named."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from sling_ros.core.phases import prepare
    ms = mission("lab_ideal")
    with on_streaming_drivers(ros, ms) as (drivers, ctrl, sup, op, ex):
        diagnostics = op.create_publisher(DiagnosticArray, names.DIAGNOSTICS, qos.DIAGNOSTICS)
        diagnostics.publish(DiagnosticArray(status=[DiagnosticStatus(
            name=DRIVE.name, level=DiagnosticStatus.ERROR, message="hub drive: no heartbeat")]))
        spin_until(ex, lambda: sup.drives_error is not None)
        assert sup.protection.tripped_at is None  # nothing to trip before the start
        assert op.call(ex, names.START).success
        spin_until(ex, lambda: sup.protection.tripped_at is not None)
    trips = [e for e in sup.events if e["event"].startswith("trip")]
    assert trips[0]["event"] == "trip: drives, before the start: hub drive: no heartbeat"
    t0 = prepare(ms).initial.time  # at the first states the mission takes
    assert t0 <= trips[0]["t_s"] <= t0 + ms.control_period + 1e-9


# A node declaring the parameters as the loop's nodes do; whether ros.runner puts it
# under SCHED_FIFO (in a process of its own: never pytest's threads).
PRIORITISED = """
import os, sys, rclpy
from rclpy.parameter import Parameter
from sling_ros.ros.runner import prioritise
rclpy.init()
for mode, priority in (("lockstep", 50.0), ("realtime", 0.0), (None, 50.0)):
    given = [Parameter("realtime_priority", value=priority)]
    given += [Parameter("mode", value=mode)] if mode else []  # the drive node has none
    node = rclpy.create_node("prioritised", parameter_overrides=given,
                             automatically_declare_parameters_from_overrides=True)
    prioritise(node)
    print(mode, sorted({os.sched_getscheduler(int(t)) for t in os.listdir("/proc/self/task")}))
    node.destroy_node()
rclpy.shutdown()
"""


def test_only_a_node_that_keeps_wall_time_goes_under_sched_fifo(ros):
    out = subprocess.run([sys.executable, "-c", PRIORITISED], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines() == [f"lockstep [{os.SCHED_OTHER}]",  # runs flat out
                                       f"realtime [{os.SCHED_OTHER}]",  # priority 0: off
                                       f"None [{os.SCHED_FIFO}]"]  # every thread, DDS's too


def test_the_hot_path_serves_its_timer_once_reset_and_gives_message_info(ros):
    """The HotPathExecutor serves a hot timer (cancelled until reset, as the
    simulator's pacer waits for the first command) and a subscription that asks for
    its message info, whose receive stamp `convert.received_at` puts on the monotonic
    clock."""
    from std_msgs.msg import String

    from sling_ros.ros.runner import HotPathExecutor
    ros(graph_params())
    node = Node("hot_path_probe")
    ticks, infos = [], []
    timer = node.create_timer(0.01, lambda: ticks.append(time.monotonic()))
    timer.cancel()
    pub = node.create_publisher(String, "/hot_path_probe", qos.STREAM)
    sub = node.create_subscription(String, "/hot_path_probe",
                                   lambda msg, info: infos.append((info, time.monotonic())),
                                   qos.STREAM)
    executor = HotPathExecutor(lambda: (sub, timer))
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 0.3
        executor.spin_until(lambda: time.monotonic() > deadline)
        assert ticks == []  # cancelled: never woke the wait
        timer.reset()
        pub.publish(String(data="x"))
        deadline = time.monotonic() + 10.0
        executor.spin_until(lambda: (len(ticks) >= 5 and infos) or time.monotonic() > deadline)
        assert len(ticks) >= 5 and len(infos) == 1
        info, taken_at = infos[0]
        received = convert.received_at(info)
        assert taken_at - 1.0 < received <= time.monotonic()
    finally:
        executor.shutdown()
        node.destroy_node()


def test_a_state_the_history_cannot_take_is_counted_and_offered_again(ros):
    """A reliable reader that takes nothing (a recorder fallen far behind, a stopped
    process) fills the state publisher's history; Fast DDS then refuses the write.
    The simulator counts it and goes on, offering the state again, instead of dying
    mid-mission."""
    ros(graph_params(control_period=0.001))  # 11 853 steps: more than the history holds
    sim, probe = SimNode(), Probe()
    stuck = Node("stuck_reader")  # never spun: its history fills
    stuck.create_subscription(JointState, names.STATE, lambda m: None, qos.STREAM)
    ex = SingleThreadedExecutor()
    ex.add_node(sim)
    ex.add_node(probe)
    try:
        spin_until(ex, lambda: probe.states and sim.state_pub.get_subscription_count() == 2)
        deadline = time.monotonic() + 60.0
        while not sim.failed_publishes:  # answer every state, as a controller does
            assert time.monotonic() < deadline, f"no refused write after {sim.k} steps"
            if probe.states:
                probe.pub.publish(convert.command_message(probe.states.pop().header.stamp,
                                                          0.0, 0.0))
            ex.spin_once(timeout_sec=0.05)
        k = sim.k
        stuck.destroy_node()  # the reader goes: the state offered again gets through
        spin_until(ex, lambda: probe.states
                   and convert.state_from_message(probe.states[-1]).t == sim.now)
        assert sim.k == k and sim.failed_publishes >= 1
    finally:
        for n in (sim, probe):
            n.destroy_node()
