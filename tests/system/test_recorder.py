"""The recorder as a real process: a clean stop keeps every message, a SIGKILL
loses at most the last flush period (one second), and what it leaves is recovered."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import JointState

from sling_ros.launcher.processes import ros_domain
from sling_ros.core.dynamics import SlingState
from sling_ros.core.plant import Measurement
from sling_ros.nodes import RECORDER, SUPERVISOR
from sling_ros.recording.bag import recover
from sling_ros.ros import convert, names, qos
from sling_ros.ros.params import mission_parameters, params_file
from tests.conftest import mission
from tests.faults.test_exits import deploying
from tests.processes import Probe, child, end, explicit_domain, sling_command
from tests.ros.test_nodes import read_bag
from tests.rosbag2_format import check_bag

EXE = str(Path(sys.executable).parent / RECORDER.executable)
STATE = Measurement(SlingState(0.0, 3.0, 0.2, 0.0, 0.5, 0.1), 0.01, 0.4, 0.03, 0.04, 0.05, 0.0)


@pytest.fixture
def recorder(tmp_path):
    """(publisher node, recorder process, bag path) on a domain of their own."""
    with ros_domain(None) as domain:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        bag = tmp_path / "bag"
        params = tmp_path / "params.yaml"
        params.write_text(params_file({RECORDER.name: {**mission_parameters(mission("lab_ideal")),
                                                       "bag_path": str(bag)}}))
        proc = subprocess.Popen([EXE, "--ros-args", "--params-file", str(params)], env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        rclpy.init()
        node = Node("state_source")
        pub = node.create_publisher(JointState, names.STATE, qos.STREAM)
        try:
            deadline = time.monotonic() + 20.0
            while pub.get_subscription_count() < 1:
                assert time.monotonic() < deadline and proc.poll() is None, "recorder not found"
                rclpy.spin_once(node, timeout_sec=0.05)
            time.sleep(1.0)  # the recorder's side of the match may come later: let it settle
            yield pub, proc, bag
        finally:
            node.destroy_node()
            rclpy.try_shutdown()
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=10)


def publish_for(pub, seconds: float, rate_hz: float = 200.0) -> list[tuple[int, float]]:
    """Publish states for `seconds`; return (stamp ns, wall time) of each."""
    sent, t0, k = [], time.monotonic(), 0
    while time.monotonic() - t0 < seconds:
        stamp = 0.005 * k
        pub.publish(convert.state_message(stamp, STATE))
        sent.append((convert.nanoseconds(stamp), time.monotonic()))
        k += 1
        time.sleep(1.0 / rate_hz)
    return sent


def recorded_stamps(bag: Path) -> list[int]:
    return [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            for topic, _, m in read_bag(bag) if topic == "/" + names.STATE]


def test_sigint_closes_the_bag_with_every_message(recorder):
    pub, proc, bag = recorder
    sent = publish_for(pub, 2.0)
    time.sleep(0.5)  # let the last ones arrive
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=10) == 0
    assert recorded_stamps(bag) == [s for s, _ in sent]


@pytest.mark.parametrize("seconds", [2.6])  # not a flush boundary (the unit test kills at random)
def test_sigkill_loses_at_most_the_last_flush_period(recorder, seconds):
    pub, proc, bag = recorder
    sent = publish_for(pub, seconds)
    killed_at = time.monotonic()
    proc.kill()
    proc.wait(timeout=10)
    done = recover(bag)  # the file it was writing, completed
    assert done.completed == [f"{bag.name}_0.mcap"] and not done.still_recording
    got = recorded_stamps(bag)
    flush = RECORDER.param("flush_period").default
    must_have = [s for s, wall in sent if wall < killed_at - flush - 0.3]  # 0.3 s: delivery
    assert must_have and set(must_have) <= set(got)
    assert got == [s for s, _ in sent][:len(got)]  # in order, nothing missing, no stranger
    check_bag(bag)


def test_a_recorder_that_fell_behind_writes_all_that_was_acknowledged(recorder):
    """Stopped (as a loaded machine stalls it) while a burst is published, then asked
    to end the moment the writer sees everything acknowledged: nothing is lost."""
    pub, proc, bag = recorder
    proc.send_signal(signal.SIGSTOP)
    sent = []
    for k in range(2000):
        pub.publish(convert.state_message(0.005 * k, STATE))
        sent.append(convert.nanoseconds(0.005 * k))
    proc.send_signal(signal.SIGCONT)
    assert pub.wait_for_all_acked(Duration(seconds=20))
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=20) == 0
    assert recorded_stamps(bag) == sent


def test_a_run_whose_recorder_stalls_at_its_end_records_every_message(tmp_path):
    """`sling run` in lockstep, its recorder stopped from mid-deployment for 1.5 s (as
    a loaded machine stalls it): the simulator and the controller, stopped meanwhile
    or after, end only once the recorder holds all they sent."""
    domain = explicit_domain()
    run = subprocess.Popen(sling_command("lab_ideal", "--domain", str(domain), "--runs-dir",
                                         str(tmp_path)), stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    try:
        recorder = child(run, RECORDER.executable)
        with Probe(domain) as probe:
            probe.spin_until(lambda: deploying(probe) or run.poll() is not None, 60.0,
                             "the deployment")
        os.kill(recorder, signal.SIGSTOP)
        # past the mission's end (about 1 s more in lockstep), unless the stopped reader
        # holds the lockstep back (reliable, keep-all: it may), and short of the
        # supervisor's stale_timeout (2 s), past which a plant held back that long
        # counts as lost (once in CI: "plant silent", the mission failed)
        time.sleep(1.5)
        os.kill(recorder, signal.SIGCONT)
        out, err = run.communicate(timeout=60)
    finally:
        end(run)
    result = json.loads(out)
    messages = read_bag(result["bag_path"])
    stamp = lambda m: m.header.stamp.sec * 10**9 + m.header.stamp.nanosec  # noqa: E731
    states = sorted({stamp(m) for topic, _, m in messages if topic == "/" + names.STATE})
    commands = {stamp(m) for topic, _, m in messages if topic == "/" + names.COMMAND}
    step = round(mission("lab_ideal").control_period * 1e9)
    if len(states) < result["steps"]:  # Fast DDS lost a writer's path to the stopped
        # recorder (msg_docs/interfaces.md, Recording): never reported as a clean run
        assert result["outcome"] == "degraded", result["outcome"]
        assert f"recording incomplete: the bag holds {len(states)} states" in \
            " ".join(result["violations"]), result["violations"]
        pytest.xfail(f"the middleware lost states to the stopped recorder ({len(states)} of "
                     f"{result['steps']} recorded), and the run said so")
    assert result["outcome"] == "complete", err
    assert len(states) > result["steps"] and set(np.diff(states)) == {step}
    assert set(states[:-1]) <= commands <= set(states)  # all answered, but maybe the last
    assert any(topic == "/" + names.SUMMARY for topic, _, _ in messages), \
        (Path(result["run_dir"]) / f"{SUPERVISOR.executable}.log").read_text()
