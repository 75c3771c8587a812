"""sling_recorder_node: every topic of the interface contract (plus `extra_topics`)
into a rosbag2 bag, from the serialized messages as they arrive. Format version 9
(Jazzy), MCAP by default; each message stamped with its receive time on the ROS
clock (sim time under use_sim_time); offered QoS profiles and message
definitions recorded; the resolved mission kept in the bag's custom data.

The bag is split by duration and size, and its open file flushed every
`flush_period` of wall time (sling_ros.recording.bag), so a SIGKILL loses at
most that much; `sling report` (or `recording.bag.recover`) completes what it
left. SIGINT and SIGTERM first take every message that has arrived, then close it.
"""
from __future__ import annotations

import importlib
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from sling_ros.nodes import RECORDER
from sling_ros.recording.bag import MISSION_KEY, SplitBag
from sling_ros.ros import convert, names, qos
from sling_ros.ros.params import declare_checked, declare_mission
from sling_ros.ros.runner import run_node

DIAGNOSTICS_PERIOD = 0.5  # s wall
DISCOVERY_PERIOD = 1.0  # s wall: look for extra topics on the graph
IDLE = 0.05  # s without a message: all that had arrived is written


def message_class(msgtype: str):
    package, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


class RecorderNode(Node):
    def __init__(self):
        super().__init__(RECORDER.name)
        mission = declare_mission(self)
        self.opts = declare_checked(self, RECORDER.params)
        path = self.opts["bag_path"] or (
            f"runs/{datetime.now(timezone.utc):%Y%m%dT%H%M%SZ}-recording")
        self.bag = SplitBag(Path(path), {
            MISSION_KEY: yaml.safe_dump(mission.to_dict(), sort_keys=False)},
            self.opts["max_bag_duration"], self.opts["max_bag_size"])
        self.wanted = [t.strip() for t in self.opts["extra_topics"].split(",") if t.strip()]
        self.recording: dict[str, object] = {}  # resolved topic -> its subscription
        for topic, msgtype in names.TOPIC_TYPES.items():
            self.record(topic, msgtype, qos.for_topic(topic))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(self.opts["flush_period"], self.bag.flush, clock=steady)
        self.create_timer(DIAGNOSTICS_PERIOD, self.report, clock=steady)
        if self.wanted:
            self.create_timer(DISCOVERY_PERIOD, self.discover, clock=steady)
        self.diag_pub = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, qos.DIAGNOSTICS)
        self.get_logger().info(f"recording to {self.bag.path}")

    def record(self, topic: str, msgtype: str, profile) -> None:
        resolved = self.resolve_topic_name(topic)
        if resolved in self.recording:
            return
        self.bag.add_topic(resolved, msgtype, [qos.to_rosbags(profile)])
        self.recording[resolved] = self.create_subscription(
            message_class(msgtype), topic,
            lambda raw, t=resolved: self.bag.write(t, self.get_clock().now().nanoseconds, raw),
            profile, raw=True)

    @property
    def hot_path(self) -> tuple:
        """Every recorded topic (ros.runner): a full executor turn per message could not
        keep up with a lockstep run, and the publishers' history filled up."""
        return tuple(self.recording.values())

    def discover(self) -> None:
        """Subscribe to extra topics once a publisher shows their type and QoS."""
        for topic in self.wanted:
            resolved = self.resolve_topic_name(topic)
            if resolved in self.recording:
                continue
            infos = self.get_publishers_info_by_topic(resolved)
            if infos:
                msgtype = infos[0].topic_type
                self.record(topic, msgtype, infos[0].qos_profile)

    def report(self) -> None:
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        values = {names.recorded_count_key(t): n for t, n in self.bag.counts.items()}
        values.update({names.matched_publishers_key(t): sub.get_publisher_count()
                       for t, sub in self.recording.items()})
        values["bag"] = str(self.bag.path)
        missing = [t for t in self.wanted if self.resolve_topic_name(t) not in self.recording]
        level = DiagnosticStatus.WARN if missing else DiagnosticStatus.OK
        message = f"waiting for {', '.join(missing)}" if missing else "recording"
        array.status = [convert.status(self.get_name(), level, message, values)]
        self.diag_pub.publish(array)

    def before_exit(self, executor, deadline: float) -> None:
        """Take what has arrived and not yet been written (the last messages of the
        nodes stopped before the recorder, which they saw acknowledged): spin until
        nothing has come for IDLE s, or `deadline`."""
        for timer in list(self.timers):
            self.destroy_timer(timer)
        written, last = sum(self.bag.counts.values()), time.monotonic()
        while time.monotonic() - last < IDLE:
            if time.monotonic() > deadline:
                self.get_logger().warn("stopped with messages still arriving")
                return
            executor.spin_once(timeout_sec=IDLE / 5)
            if sum(self.bag.counts.values()) != written:
                written, last = sum(self.bag.counts.values()), time.monotonic()

    def destroy_node(self):
        try:
            self.bag.close()
        finally:
            super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(RecorderNode, args)


if __name__ == "__main__":
    sys.exit(main())
