"""Benchmark: does the recorder keep up with the state stream? A source process
(this one) publishes sling states at a paced rate for a while; the recorder
process records them; after SIGINT the bag is read back and counted. Each state's
stamp is its publish time on the system clock, so the bag's receive times give
the recording latency (a recorder stalled by a flush or a split shows here).

    .venv/bin/python bench/recorder_rate.py [--rate 1000] [--seconds 600]
        [--max-bag-duration S] [--max-bag-size B] [--json]

Targets: 1 kHz for 10 minutes without losing a message, one file per split.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rate", type=float, default=1000.0, help="states per second")
    parser.add_argument("--seconds", type=float, default=600.0)
    parser.add_argument("--max-bag-duration", type=float, default=None,
                        help="the recorder's split by duration (s); default: its own")
    parser.add_argument("--max-bag-size", type=float, default=None,
                        help="the recorder's split by size (bytes); default: its own")
    parser.add_argument("--domain", type=int, default=96)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    os.environ.update(ROS_DOMAIN_ID=str(args.domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    import numpy as np
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from sling_ros.core.config import load_mission
    from sling_ros.core.dynamics import SlingState
    from sling_ros.core.plant import Measurement
    from sling_ros.nodes import RECORDER
    from sling_ros.launcher.processes import stop_nodes
    from sling_ros.recording.bag import TYPESTORE
    from sling_ros.ros import convert, names, qos
    from sling_ros.ros.params import mission_parameters, params_file
    from rosbags.highlevel import AnyReader

    tmp = Path(tempfile.mkdtemp(prefix="sling-bench-"))
    bag = tmp / "bag"
    params = tmp / "params.yaml"
    params.write_text(params_file({RECORDER.name: {
        **mission_parameters(load_mission(ROOT / "config" / "lab_tabletop.yaml")),
        "bag_path": str(bag), **{k: v for k, v in (("max_bag_duration", args.max_bag_duration),
                                                   ("max_bag_size", args.max_bag_size))
                                 if v is not None}}}))
    proc = subprocess.Popen([str(Path(sys.executable).parent / RECORDER.executable),
                             "--ros-args", "--params-file", str(params)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rclpy.init()
    node = Node("bench_state_source")
    pub = node.create_publisher(JointState, names.STATE, qos.STREAM)
    state = Measurement(SlingState(0.0, 3.0, 0.2, 0.0, 0.5, 0.1), 0.01, 0.4, 0.03, 0.04, 0.05, 0.0)
    try:
        deadline = time.monotonic() + 30.0
        while pub.get_subscription_count() < 1:
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError("recorder not discovered within 30 s")
            rclpy.spin_once(node, timeout_sec=0.05)
        # Matching is seen from this side first; samples sent before the recorder's side
        # has matched too are lost to discovery, not to the recorder: let it settle.
        time.sleep(1.0)
        period, n = 1.0 / args.rate, int(args.rate * args.seconds)
        t0 = time.monotonic()
        for k in range(n):  # paced on the wall clock, catching up after stalls
            while time.monotonic() < t0 + k * period:
                pass
            pub.publish(convert.state_message(time.time(), state))
        wall = time.monotonic() - t0
        time.sleep(1.0)
        cpu_s = sum(int(x) for x in Path(f"/proc/{proc.pid}/stat").read_text()
                    .rsplit(")", 1)[1].split()[11:13]) / os.sysconf("SC_CLK_TCK")
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        stop_nodes([("recorder", proc)])  # SIGINT, then SIGKILL after a grace
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        states = [c for c in reader.connections if c.topic == "/" + names.STATE]
        stamps = [(t, reader.deserialize(raw, c.msgtype).header.stamp)
                  for c, t, raw in reader.messages(connections=states)]
        latency_ms = np.array([(t - s.sec * 10**9 - s.nanosec) / 1e6 for t, s in stamps])
        files = len(list(bag.glob("*.mcap")))
        size_mb = sum(p.stat().st_size for p in bag.glob("*.mcap")) / 1e6
    recorded = len(latency_ms)
    p50, p99, worst = np.percentile(latency_ms, [50, 99, 100]) if recorded else (np.nan,) * 3
    result = {"rate_hz": args.rate, "seconds": args.seconds, "published": n,
              "achieved_rate_hz": n / wall, "recorded": recorded, "lost": n - recorded,
              "files": files, "bag_mb": size_mb, "recorder_cpu_s": cpu_s, "latency_ms_p50": p50,
              "latency_ms_p99": p99, "latency_ms_max": worst, "load_average": os.getloadavg()}
    if args.json:
        print(json.dumps(result))
    else:
        print(f"recorder at {args.rate:g} Hz for {args.seconds:g} s ({os.cpu_count()} cores, "
              f"load average {os.getloadavg()[0]:.2f}; the source busy-waits on one core)")
        print("| published | achieved rate (Hz) | recorded | lost | bag files | bag MB "
              "| recorder CPU s | receive latency p50 / p99 / max (ms) |")
        print("|---|---|---|---|---|---|---|---|")
        print(f"| {n} | {n / wall:.0f} | {recorded} | {n - recorded} | {files} | {size_mb:.1f} "
              f"| {cpu_s:.1f} | {p50:.2f} / {p99:.2f} / {worst:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
