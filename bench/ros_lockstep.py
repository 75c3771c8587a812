"""Benchmark: the lockstep step rate of the ROS stack against the raw rclpy
ping-pong rate between two processes, measured in one run (the machine is
shared: compare the ratio, not the rates alone).

    .venv/bin/python bench/ros_lockstep.py [--json] [--fig5] [--repeat N]

- pingpong_rate_hz: this process publishes a sling state (sensor_msgs/JointState,
  the contract's layout and QoS) and waits for a second process to answer it
  with a command carrying the same stamp, N times, after a warm-up.
- lockstep_rate_hz: `sling run` of the Fig. 4 mission in lockstep (simulator,
  controller, supervisor listening): its own `step_rate_hz`, steps over the wall
  time from the start request to the supervisor's summary (discovery excluded),
  with --no-record as the target defines it; lockstep_recorded_rate_hz: the same
  with the recorder (the default `sling run`).
- ratio = lockstep / pingpong; target >= 0.6 (issue 3).
- --fig5: wall time of `sling run` on the Fig. 5 mission (58 h of sim time) end to
  end, start-up and recording included; target < 180 s.
Every process is ended by its PID; every wait is bounded.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
SLING = str(Path(sys.executable).parent / "sling")
TARGET_RATIO, TARGET_FIG5_S = 0.6, 180.0


def echo(domain: int) -> int:
    """The second process: answer every state with a command of the same stamp."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from sling_ros.ros import convert, names, qos
    rclpy.init()
    node = Node("bench_echo")
    pub = node.create_publisher(JointState, names.COMMAND, qos.STREAM)
    node.create_subscription(JointState, names.STATE, lambda m: pub.publish(
        convert.command_message(m.header.stamp, 0.0, 0.0)), qos.STREAM)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def pingpong(domain: int, n: int, warmup: int = 300, timeout: float = 60.0) -> float:
    """Round trips per second between this process and an echo process."""
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from sling_ros.launcher.processes import stop_nodes
    from sling_ros.core.dynamics import SlingState
    from sling_ros.core.plant import Measurement
    from sling_ros.ros import convert, names, qos
    proc = subprocess.Popen([sys.executable, __file__, "_echo", str(domain)], env=os.environ)
    rclpy.init()
    node = Node("bench_ping")
    pub = node.create_publisher(JointState, names.STATE, qos.STREAM)
    got = []
    node.create_subscription(JointState, names.COMMAND, got.append, qos.STREAM)
    state = Measurement(SlingState(0.0, 0.05, 1.0, 0.0, 100.0, 12.5), 1e5, 5e4, 5e3, 1e8, 1e8, 0.0)
    # spin_once() without a timeout (a timeout costs a timer per call) is bounded by a
    # guard condition that a wall-clock timer thread triggers at the deadline
    wake = node.create_guard_condition(lambda: None)
    alarm = threading.Timer(timeout, wake.trigger)
    try:
        deadline = time.monotonic() + timeout
        alarm.start()
        while pub.get_subscription_count() < 1 or node.count_publishers(names.COMMAND) < 1:
            rclpy.spin_once(node, timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise RuntimeError("echo process not discovered")
        for k in range(warmup + n):
            if k == warmup:
                t0 = time.perf_counter()
            got.clear()
            pub.publish(convert.state_message(float(k), state))
            while not got:
                # the echo's writer may match this reader after answering the first states
                # (volatile: that answer is lost): the warm-up offers its state again
                rclpy.spin_once(node, timeout_sec=0.2 if k < warmup else None)
                if not got and k < warmup:
                    pub.publish(convert.state_message(float(k), state))
                if time.monotonic() > deadline:
                    raise RuntimeError(f"no echo for round trip {k} within {timeout:g} s")
        return n / (time.perf_counter() - t0)
    finally:
        alarm.cancel()
        node.destroy_node()
        rclpy.try_shutdown()
        stop_nodes([("echo", proc)])  # SIGINT, then SIGKILL after a grace


def sling_run(config: str, domain: int, timeout: float, record: bool) -> tuple[float, dict]:
    """`sling run` of a mission; recorded (the default) into a scratch runs directory."""
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="sling-bench-runs-") as runs:
        recording = ["--runs-dir", runs] if record else ["--no-record"]
        out = subprocess.run([SLING, "run", "--config", str(ROOT / "config" / config), "--json",
                              "--domain", str(domain), "--timeout", str(timeout), *recording],
                             capture_output=True, text=True, timeout=timeout + 60)
    if out.returncode != 0:
        raise RuntimeError(f"sling run {config} exited {out.returncode}:\n{out.stderr[-3000:]}")
    return time.perf_counter() - t0, json.loads(out.stdout)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--fig5", action="store_true", help="also time the Fig. 5 mission")
    parser.add_argument("--repeat", type=int, default=1, help="alternate the two, take medians")
    parser.add_argument("-n", type=int, default=3000, help="ping-pong round trips")
    parser.add_argument("--domain", type=int, default=95)
    args = parser.parse_args()
    os.environ.update(ROS_DOMAIN_ID=str(args.domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    load_before = os.getloadavg()
    pings, steps, recorded = [], [], []
    for _ in range(args.repeat):
        pings.append(pingpong(args.domain, args.n))
        steps.append(sling_run("paper_fig4.yaml", args.domain - 1, 300.0, False)[1]["step_rate_hz"])
        recorded.append(sling_run("paper_fig4.yaml", args.domain - 1, 300.0, True)[1][
            "step_rate_hz"])
    result = {"pingpong_rate_hz": statistics.median(pings),
              "lockstep_rate_hz": statistics.median(steps),
              "lockstep_recorded_rate_hz": statistics.median(recorded)}
    result["ratio"] = result["lockstep_rate_hz"] / result["pingpong_rate_hz"]
    if args.fig5:
        wall, summary = sling_run("paper_fig5.yaml", args.domain - 2, 900.0, True)
        result.update(fig5_wall_s=wall, fig5_steps=summary["steps"],
                      fig5_step_rate_hz=summary["step_rate_hz"])
    result["load_average"] = [load_before, os.getloadavg()]
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"ROS lockstep vs raw rclpy ping-pong ({os.cpu_count()} cores, load average "
          f"{load_before[0]:.2f} before, {os.getloadavg()[0]:.2f} after; "
          f"median of {args.repeat})")
    print("| measurement | value | target |")
    print("|---|---|---|")
    print(f"| pingpong_rate_hz | {result['pingpong_rate_hz']:.0f} | |")
    print(f"| lockstep_rate_hz (Fig. 4, 1966 steps, --no-record) | "
          f"{result['lockstep_rate_hz']:.0f} | |")
    print(f"| ratio | {result['ratio']:.2f} | >= {TARGET_RATIO} "
          f"({'met' if result['ratio'] >= TARGET_RATIO else 'NOT met'}) |")
    print(f"| lockstep_recorded_rate_hz (the same, recorded) | "
          f"{result['lockstep_recorded_rate_hz']:.0f} | |")
    if args.fig5:
        print(f"| Fig. 5 through ROS, recorded, wall (s) | {result['fig5_wall_s']:.1f} "
              f"({result['fig5_steps']} steps, {result['fig5_step_rate_hz']:.0f} steps/s) "
              f"| < {TARGET_FIG5_S:g} ({'met' if result['fig5_wall_s'] < TARGET_FIG5_S else 'NOT met'}) |")
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "_echo":
        os.environ["ROS_DOMAIN_ID"] = sys.argv[2]
        sys.exit(echo(int(sys.argv[2])))
    sys.exit(main())
