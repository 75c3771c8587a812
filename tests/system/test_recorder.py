"""The recorder as a real process: a clean stop keeps every message, a SIGKILL
loses at most the last segment (one second), and what it leaves reads back."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState

from sling_ros.launcher.processes import ros_domain
from sling_ros.core.dynamics import SlingState
from sling_ros.core.plant import Measurement
from sling_ros.nodes import RECORDER
from sling_ros.ros import convert, names, qos
from sling_ros.ros.params import mission_parameters, params_file
from tests.conftest import mission
from tests.ros.test_nodes import read_bag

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
        params.write_text(params_file({RECORDER.name: {**mission_parameters(mission("lab_tabletop")),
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


def test_sigkill_loses_at_most_the_last_segment(recorder):
    pub, proc, bag = recorder
    sent = publish_for(pub, 3.5)
    killed_at = time.monotonic()
    proc.kill()
    proc.wait(timeout=10)
    got = set(recorded_stamps(bag))  # the bag reads although the recorder never closed it
    segment = next(p.default for p in RECORDER.params if p.name == "segment_period")
    must_have = [s for s, wall in sent if wall < killed_at - segment - 0.3]
    assert must_have and set(must_have) <= got
    assert len(got) >= 0.6 * len(sent)
    assert not (set(got) - {s for s, _ in sent})
