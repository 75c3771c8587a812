"""A foreign node on the run's domain, as a stray test script or a misconfigured
rig would be: its commands are not obeyed, its states not answered, its
supervisor modes not heeded, and the run trips naming it; judged from the plant's own states after the run. Lab runs on
motor drivers (the simulator standing in), each on a ROS domain of its own."""
from __future__ import annotations

import json
import subprocess
import time
from contextlib import contextmanager

import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from sling_ros.core.phases import prepare
from sling_ros.core.vocabulary import MODE_RUN
from sling_ros.core.plant import Plant
from sling_ros.ros import convert, names, qos
from sling_ros.ros.guard import UNNAMED
from tests.conftest import mission
from tests.processes import Probe, assert_held, drivers, end, explicit_domain, sling_command

INTRUDER = "intruder"
NAMED = (f": {INTRUDER} ", f": {UNNAMED} ")  # as the graph names it by the time of the trip


@contextmanager
def run_with_intruder(tmp_path, publish):
    """A lab run on motor drivers (the simulator standing in); once it deploys,
    `publish(probe)` sets the probe (node INTRUDER) publishing. Yields the exit
    code, the JSON, the probe, and when the intruder began; the drivers run on for
    the caller to watch."""
    domain = explicit_domain()
    with drivers(tmp_path, domain), Probe(domain, INTRUDER) as probe:
        run = subprocess.Popen(sling_command("lab_ideal", "--mode", "drivers", "--domain",
                                             str(domain), "--command-timeout", "0.5"),
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            probe.spin_until(lambda: probe.states and probe.states[-1][1].state.length > 0.2
                             or run.poll() is not None, 60.0, "the deployment")
            began = time.monotonic()
            publish(probe)
            probe.spin_until(lambda: run.poll() is not None, 60.0, "the end of the run")
            out, err = run.communicate(timeout=30)
        finally:
            end(run)
        assert out, err
        yield run.returncode, json.loads(out), probe, began


def after_the_run(probe: Probe, seconds: float = 1.5) -> list:
    """The drivers' own states once `sling run` has gone (its controller stopped):
    the real ones, not the forged (those have the start's 0.1 m of tether)."""
    gone = time.monotonic()
    probe.spin_for(seconds)
    return [s for s in probe.since(gone + 0.3) if s.state.length > 0.15]


def test_commands_from_a_foreign_node_are_not_obeyed(tmp_path):
    """It answers every state with 50 N m and 100 m/s, as once drove the tension to
    1e11 N. The simulator applies no command while it publishes, and holds."""
    def publish(probe):
        node = probe.node
        pub = node.create_publisher(JointState, names.COMMAND, qos.REALTIME_STREAM)
        node.create_subscription(
            JointState, names.STATE,
            lambda m: pub.publish(convert.command_message(m.header.stamp, 50.0, 100.0)),
            qos.LATEST)
    with run_with_intruder(tmp_path, publish) as (code, result, probe, began):
        assert code == 1 and result["outcome"] == "tripped", result.get("violations")
        violation = result["violations"][0]
        assert violation.startswith("foreign publisher(s) on /sling/joint_commands")
        assert any(name in violation for name in NAMED), violation
        states = probe.since(began)
        assert max(s.state.theta_dot for s in states) < 3.0 * 1.01  # not spun up
        assert max(s.tension for s in states) < 3.0  # N; the offline peak is 2.65
        held = after_the_run(probe)  # the intruder still publishing: still refused
        assert_held(held)
        assert held[-1].state.length < mission("lab_ideal").final_length


@pytest.mark.parametrize("future", [True, False], ids=["stamped-10000s", "stamped-now"])
def test_states_from_a_foreign_node_are_not_answered(tmp_path, future):
    """A second state publisher, its state the mission's start (0.1 m of tether),
    stamped 10 000 s (once ended a mission "complete" after 1.7 s) or just after
    the plant's newest. The controller answers no state while it publishes; the
    simulator's watchdog holds the sling."""
    setup = prepare(mission("lab_ideal"))
    forged = Plant(setup.params, setup.initial.state, setup.initial.input_energy).measure()

    def publish(probe):
        pub = probe.node.create_publisher(JointState, names.STATE, qos.REALTIME_STREAM)

        def forge():
            t = 10_000.0 if future else probe.states[-1][1].t + 0.001
            pub.publish(convert.state_message(t, forged))
        probe.node.create_timer(0.01, forge)
    with run_with_intruder(tmp_path, publish) as (code, result, probe, began):
        assert code == 1 and result["outcome"] == "tripped", result.get("violations")
        violation = result["violations"][0]
        assert violation.startswith("foreign publisher(s) on /sling/joint_states")
        assert any(name in violation for name in NAMED), violation
        assert_held(after_the_run(probe))
        assert not result["completed"]


def test_supervisor_modes_from_a_foreign_node_are_not_heeded(tmp_path):
    """It publishes `run` on the supervisor's mode topic every 10 ms, as a stray
    script would undo a trip's hold. The supervisor trips naming it; the
    controller, its supervisor no longer the only voice there, takes no mode
    message and holds; after the run the drivers hold by themselves."""
    def publish(probe):
        pub = probe.node.create_publisher(String, names.SUPERVISOR_MODE, qos.LATCHED)
        probe.node.create_timer(0.01, lambda: pub.publish(String(data=MODE_RUN)))
    with run_with_intruder(tmp_path, publish) as (code, result, probe, began):
        assert code == 1 and result["outcome"] == "tripped", result.get("violations")
        violation = result["violations"][0]
        assert violation.startswith("foreign publisher(s) on /sling/supervisor/mode")
        assert any(name in violation for name in NAMED), violation
        # from the trip on (the winch's stop at its acceleration limit aside), through
        # the run's end and after it, the plant's own states show the sling held
        tripped = next(e["t_s"] for e in result["events"] if e["event"].startswith("trip"))
        during = [s for s in probe.since(began) if s.t > tripped + 0.3]
        held = after_the_run(probe)  # the intruder still publishing
        assert_held(during + held, rel=0.012)  # the controller's hold, then the drivers'
        assert held[-1].state.length < mission("lab_ideal").final_length
