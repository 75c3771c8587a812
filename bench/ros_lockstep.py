"""Benchmark: the lockstep ROS stack's stepping rate against the raw rclpy
round-trip rate between two processes, measured in one run (same machine state).

    .venv/bin/python bench/ros_lockstep.py [--json] [--fig5] [--domain ID] [-n N]

(a) pingpong_rate_hz: two OS processes of this script (`_ping`, `_echo`) on
    ROS_DOMAIN_ID = --domain (default 90), ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST.
    `_ping` publishes a sensor_msgs/JointState laid out like the sling state
    (names hub, tether_reel, tether_swing; 3 positions, velocities, efforts) on
    names.STATE; `_echo` answers each with a command-layout JointState carrying
    the same header stamp on names.COMMAND (convert.command_message, what the
    controller sends); `_ping` sends the next state only when the echo of the
    current one has arrived. Both use qos.STREAM and a SingleThreadedExecutor
    spin_once loop (what rclpy.spin does, plus a bounded lifetime); the next
    state is published from the echo's callback, as the simulator does. Like
    the simulator, `_ping` re-offers an unanswered state after 0.25 s (counted
    as "resends"). Before timing: matched subscribers/publishers on both topics
    (bounded wait), a handshake (first echo) and --warmup round trips; then
    rate = N / (wall time from sending state 1 of N to receiving echo N).
(b) lockstep_rate_hz: `sling run --config config/paper_fig4.yaml --json
    --domain <domain+1>` (the `sling` script beside sys.executable). Start-up,
    discovery and shutdown are excluded by a listener process (`_listen`) that
    subscribes to names.STATE on that domain with qos.STREAM and records the wall
    arrival time of the first message of each header stamp. The stamp gives the
    control step k = (stamp - t0) / control_period (t0 and the period from the
    mission, as the simulator computes them). Before the start request the
    simulator re-offers state k = 0 every 0.25 s, and after the supervisor has
    declared the mission complete (at sim time run_end_s of the JSON summary,
    step k_end) the stack keeps stepping until `sling run` stops it, so neither
    end of the raw message stream is the mission: the window is the first
    arrival of k = k_first (the first step >= 1 the listener saw, normally 1)
    to the first arrival of k = k_end, and
        lockstep_rate_hz = (k_end - k_first) / window.
    k_end, not the summary's `steps`, ends the window: `steps` counts the states
    the supervisor received (its rows - 1), which is less than the simulator's
    steps when the supervisor lost states (a reliable keep-last-100 reader that
    falls behind on a loaded machine); both are shown. A listener that joins
    late starts at a later k_first; states the listener itself loses only
    matter at the window's end, where the last step it saw stands in for k_end.
    Each of those steps is one full lockstep round trip: simulator publishes
    /clock and the state, controller answers, simulator integrates one period.
    This is preferred to subtracting a separately measured start-up time,
    which varies by seconds with discovery. Cost of the method: the listener is
    a 4th process of the graph and one more subscriber of sling/joint_states
    (3 instead of the controller and the supervisor), so the simulator delivers
    each state to one more reader; the result is, if anything, slightly low.
(c) ratio = lockstep_rate_hz / pingpong_rate_hz; target >= 0.6. With
    --repeat R the two measurements alternate R times and the medians are used.
(d) --fig5: `sling run --config config/paper_fig5.yaml --json --domain <domain+2>`
    timed end to end (the command's wall time, including start-up, discovery and
    shutdown; no listener attached), with the steps of its JSON; target < 180 s.

Every wait is bounded; every child is ended by its PID (SIGINT, then SIGKILL
after a grace period), also when the benchmark itself is interrupted. If a
`sling run` fails, its output is printed verbatim and the benchmark exits 1.
Machine state: load averages and the number of other sling/ROS python
processes before and after, and per phase the CPU cores the whole machine was
busy, split into ours (children included) and others' (/proc/stat minus
getrusage): the machine is shared, and others' load moves both rates.
This is a benchmark, not a test: it asserts nothing, it reports.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

FIG4 = ROOT / "config" / "paper_fig4.yaml"
FIG5 = ROOT / "config" / "paper_fig5.yaml"
RATIO_TARGET = 0.6
FIG5_TARGET_S = 180.0
RESEND_PERIOD = 0.25  # s, as the simulator's lockstep re-offer
GRACE = 5.0  # s between SIGINT and SIGKILL
CHILD_LIFETIME = 900.0  # s: an orphaned echo/listener ends itself after this


# --------------------------------------------------------------------------- helpers

def ros_env(domain: int) -> dict[str, str]:
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                PYTHONUNBUFFERED="1")


def stop(proc: subprocess.Popen | None, grace: float = GRACE) -> int | None:
    """End one child by its PID: SIGINT, then SIGKILL after `grace` seconds."""
    if proc is None:
        return None
    if proc.poll() is None:
        try:
            proc.send_signal(signal.SIGINT)
            return proc.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            proc.kill()
    try:
        return proc.wait(timeout=grace)
    except subprocess.TimeoutExpired:
        return None


def wait_for_file(path: Path, proc: subprocess.Popen, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.02)
    return False


def role_main(make, lifetime: float) -> int:
    """Run one node with a SingleThreadedExecutor until SIGINT/SIGTERM, `lifetime`
    seconds, or `node.done`; returns the node's exit code.

    The loop is rclpy.spin's own (`while ok: executor.spin_once()`, no timeout:
    a spin_once timeout builds a Timer per call) plus a flag check; a wake-up
    timer on the node bounds the time between checks."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    rclpy.init(args=[])
    node = executor = None
    code = 0
    try:
        node = make()
        node.create_timer(0.5, lambda: None)  # wake-up: the lifetime check runs
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        deadline = time.monotonic() + lifetime
        while not getattr(node, "done", False) and time.monotonic() < deadline:
            executor.spin_once()
        code = getattr(node, "finish", lambda: 0)()
    except (KeyboardInterrupt, ExternalShutdownException):
        if node is not None and hasattr(node, "finish"):
            code = node.finish()
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


# --------------------------------------------------------------------------- roles

def role_echo(args) -> int:
    """Process B: answer every state with a command carrying the same stamp."""
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from sling_ros.ros import convert, names, qos

    class Echo(Node):
        def __init__(self):
            super().__init__("bench_echo")
            self.pub = self.create_publisher(JointState, names.COMMAND, qos.STREAM)
            self.create_subscription(JointState, names.STATE, self.on_state, qos.STREAM)

        def on_state(self, msg):
            self.pub.publish(convert.command_message(msg.header.stamp, 0.0, 0.0))

    return role_main(Echo, args.lifetime)


def role_ping(args) -> int:
    """Process A: send a state, wait for its echo, send the next; print one JSON line."""
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from sling_ros.ros import convert, names, qos

    class Ping(Node):
        def __init__(self):
            super().__init__("bench_ping")
            self.pub = self.create_publisher(JointState, names.STATE, qos.STREAM)
            self.sub = self.create_subscription(JointState, names.COMMAND, self.on_echo,
                                                qos.STREAM)
            self.t_created = time.monotonic()
            self.deadline = self.t_created + args.match_timeout
            self.phase = "match"
            self.k = 0  # stamp of the state in flight: k seconds
            self.total = args.warmup + args.n
            self.sent_at = 0.0
            self.rtts: list[float] = []
            self.t_first = self.t_last = None
            self.resends = self.stale = 0
            self.match_s = self.handshake_s = None
            self.error = None
            self.done = False
            self.create_timer(0.05, self.tick)

        def send(self):
            msg = JointState()
            msg.header.stamp = convert.stamp(float(self.k))
            msg.name = list(names.STATE_JOINTS)
            x = 1e-3 * self.k
            msg.position = [x, 1.0 + x, 0.5 * x]
            msg.velocity = [0.05, 1.0, 0.0]
            msg.effort = [1.0e5, 5.0e4, 0.0]
            self.sent_at = time.perf_counter()
            self.pub.publish(msg)

        def tick(self):
            now = time.monotonic()
            if self.phase == "match":
                if self.pub.get_subscription_count() >= 1 and self.sub.get_publisher_count() >= 1:
                    self.match_s = now - self.t_created
                    self.phase = "handshake"
                    self.deadline = now + args.match_timeout
                    self.send()
                elif now > self.deadline:
                    self.fail(f"no matched echo within {args.match_timeout:g} s")
                return
            if now > self.deadline:
                self.fail(f"{self.phase}: stuck at round trip {self.k} of {self.total}")
            elif time.perf_counter() - self.sent_at >= RESEND_PERIOD:
                if self.phase == "run":
                    self.resends += 1
                self.send()

        def fail(self, why):
            self.error = why
            self.done = True

        def on_echo(self, msg):
            t = time.perf_counter()
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            if stamp != convert.nanoseconds(float(self.k)) or self.done:
                self.stale += 1
                return
            if self.phase == "handshake":
                self.handshake_s = time.monotonic() - self.t_created
                self.phase = "run"
                self.deadline = time.monotonic() + args.run_timeout
            elif self.k > args.warmup:
                self.rtts.append(t - self.sent_at)
            if self.k == self.total:
                self.t_last = t
                self.done = True
                return
            self.k += 1
            if self.k == args.warmup + 1:
                self.t_first = time.perf_counter()
            self.send()

        def finish(self):
            if self.error or self.t_last is None:
                print(json.dumps({"error": self.error or "interrupted", "k": self.k}), flush=True)
                return 1
            rtts = sorted(self.rtts)

            def pct(p):
                return 1e6 * rtts[min(len(rtts) - 1, int(p / 100 * len(rtts)))]

            wall = self.t_last - self.t_first
            print(json.dumps({"rate_hz": args.n / wall, "n": args.n, "warmup": args.warmup,
                              "wall_s": wall, "p50_us": pct(50), "p99_us": pct(99),
                              "max_us": 1e6 * rtts[-1], "resends": self.resends,
                              "stale": self.stale, "match_s": self.match_s,
                              "handshake_s": self.handshake_s}), flush=True)
            return 0

    return role_main(Ping, args.lifetime)


def role_listen(args) -> int:
    """The 4th process of the lockstep graph: first wall arrival of every state stamp."""
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from sling_ros.ros import names, qos

    out = Path(args.out)

    class Listen(Node):
        def __init__(self):
            super().__init__("bench_listen")
            self.first: dict[int, float] = {}
            self.count = 0
            self.create_subscription(JointState, names.STATE, self.on_state, qos.STREAM)
            Path(str(out) + ".ready").write_text("ready\n")

        def on_state(self, msg):
            t = time.perf_counter()
            self.count += 1
            self.first.setdefault(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec, t)

        def finish(self):
            out.write_text(json.dumps({"count": self.count,
                                       "first": sorted(self.first.items())}))
            return 0

    return role_main(Listen, args.lifetime)


# --------------------------------------------------------------------------- orchestration

class RunFailed(Exception):
    pass


def child(argv: list[str], domain: int, log: Path, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(Path(__file__).resolve()), *argv],
                            env=ros_env(domain), stderr=open(log, "w"), **kw)


def measure_pingpong(args, tmp: Path) -> dict:
    from sling_ros.cli.run import ros_domain  # the per-domain lock `sling run` uses
    common = ["--domain", str(args.domain), "--lifetime", str(CHILD_LIFETIME)]
    with ros_domain(args.domain):
        echo = ping = None
        try:
            echo = child(["_echo", *common], args.domain, tmp / "echo.err")
            ping = child(["_ping", *common, "-n", str(args.n), "--warmup", str(args.warmup),
                          "--match-timeout", str(args.match_timeout),
                          "--run-timeout", str(args.run_timeout)],
                         args.domain, tmp / "ping.err", stdout=subprocess.PIPE, text=True)
            try:
                out, _ = ping.communicate(timeout=2 * args.match_timeout + args.run_timeout + 30)
            except subprocess.TimeoutExpired:
                stop(ping)
                out = ""
        finally:
            codes = (stop(ping), stop(echo))
    lines = [ln for ln in (out or "").splitlines() if ln.startswith("{")]
    result = json.loads(lines[-1]) if lines else {"error": "no result"}
    if "error" in result or codes[0] != 0:
        raise RunFailed(f"pingpong failed: {result} (exit codes ping/echo {codes})\n"
                        f"ping stderr:\n{(tmp / 'ping.err').read_text()}\n"
                        f"echo stderr:\n{(tmp / 'echo.err').read_text()}")
    return result


def sling_run(config: Path, domain: int, timeout: float) -> tuple[float, dict]:
    """`sling run --config CONFIG --json --domain D`: (command wall time, its JSON)."""
    sling = str(Path(sys.executable).parent / "sling")
    cmd = [sling, "run", "--config", str(config), "--json", "--domain", str(domain)]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        stop(proc, grace=15.0)  # `sling run` stops its own nodes on SIGINT
        out, err = proc.communicate(timeout=GRACE)
        raise RunFailed(f"`{' '.join(cmd)}` did not finish within {timeout:g} s\n"
                        f"--- stdout ---\n{out}\n--- stderr ---\n{err}")
    finally:
        if proc.poll() is None:
            stop(proc, grace=15.0)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RunFailed(f"`{' '.join(cmd)}` exited {proc.returncode}\n"
                        f"--- stdout ---\n{out}\n--- stderr ---\n{err}")
    try:
        return wall, json.loads(out)
    except json.JSONDecodeError:
        raise RunFailed(f"`{' '.join(cmd)}`: output is not JSON\n--- stdout ---\n{out}\n"
                        f"--- stderr ---\n{err}") from None


def measure_lockstep(args, tmp: Path) -> dict:
    from sling_ros.core.config import load_mission
    from sling_ros.core.scenarios import initial_conditions
    from sling_ros.core.simulate import nanoseconds

    ms = load_mission(FIG4)
    t0_ns, dt_ns = nanoseconds(initial_conditions(ms).time), nanoseconds(ms.control_period)
    domain = args.domain + 1
    out = tmp / "listen.json"
    listener = None
    try:
        listener = child(["_listen", "--domain", str(domain), "--lifetime", str(CHILD_LIFETIME),
                          "--out", str(out)], domain, tmp / "listen.err")
        if not wait_for_file(Path(str(out) + ".ready"), listener, 30.0):
            raise RunFailed("listener did not start within 30 s:\n"
                            + (tmp / "listen.err").read_text())
        wall, summary = sling_run(FIG4, domain, args.run_timeout + 120)
    finally:
        code = stop(listener)
    if code != 0 or not out.exists():
        raise RunFailed(f"listener exited {code}:\n" + (tmp / "listen.err").read_text())
    seen = json.loads(out.read_text())
    first: dict[int, float] = {}
    for stamp, t in seen["first"]:
        k, rem = divmod(stamp - t0_ns, dt_ns)
        if rem == 0 and k >= 0:
            first[k] = t
    steps = int(summary["steps"])  # states the supervisor used (see the docstring)
    k_end = round((nanoseconds(float(summary["run_end_s"])) - t0_ns) / dt_ns)
    ks = sorted(k for k in first if 1 <= k <= k_end)
    if len(ks) < 2:
        raise RunFailed(f"listener did not see the mission's steps 1..{k_end}: "
                        f"{len(first)} stamps seen, k range {min(first, default=None)}.."
                        f"{max(first, default=None)}")
    k_first, k_last = ks[0], ks[-1]  # k_last = k_end unless that very sample was lost
    window = first[k_last] - first[k_first]
    return {"lockstep_rate_hz": (k_last - k_first) / window, "steps": steps, "k_end": k_end,
            "k_first": k_first, "k_last": k_last, "window_s": window,
            "missing_in_window": (k_last - k_first + 1) - len(ks),
            "listener_messages": seen["count"], "listener_max_k": max(first),
            "command_wall_s": wall, "mode": summary.get("mode"),
            "outcome": summary.get("outcome"), "domain": domain}


def machine_state() -> dict:
    la = os.getloadavg()
    return {"loadavg_1_5_15": [round(x, 2) for x in la], "cpu_count": os.cpu_count()}


def foreign_ros_processes() -> int:
    """Python processes of the sling stack (or of this benchmark) that are not this
    process, its ancestors or its children: other load on the machine."""
    def stat(pid):
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()

    mine, pid = {os.getpid()}, os.getpid()
    while pid > 1:  # ancestors (the shell that started us mentions this script)
        try:
            pid = int(stat(pid)[1])
        except (OSError, ValueError, IndexError):
            break
        mine.add(pid)
    n = 0
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) in mine:
            continue
        try:
            argv = (d / "cmdline").read_bytes().decode(errors="replace").split("\0")
            ppid = int(stat(d.name)[1])
        except (OSError, ValueError, IndexError):
            continue
        if (ppid != os.getpid() and Path(argv[0]).name.startswith("python")
                and any("sling" in a or "ros_lockstep" in a for a in argv[1:])):
            n += 1
    return n


class CpuMeter:
    """CPU the whole machine spent while a phase ran, split into ours (this
    process and its reaped children, grandchildren included) and others'."""
    HZ = os.sysconf("SC_CLK_TCK")

    @classmethod
    def _busy(cls) -> float:
        f = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
        return (f[0] + f[1] + f[2] + f[5] + f[6] + f[7]) / cls.HZ  # all but idle and iowait

    @staticmethod
    def _ours() -> float:
        return sum(r.ru_utime + r.ru_stime for r in (resource.getrusage(resource.RUSAGE_SELF),
                                                      resource.getrusage(resource.RUSAGE_CHILDREN)))

    def __init__(self):
        self.t, self.busy, self.ours = time.perf_counter(), self._busy(), self._ours()

    def read(self) -> dict:
        wall = time.perf_counter() - self.t
        busy, ours = self._busy() - self.busy, self._ours() - self.ours
        return {"wall_s": round(wall, 2), "busy_cores": round(busy / wall, 2),
                "ours_cores": round(ours / wall, 2),
                "others_cores": round(max(0.0, busy - ours) / wall, 2)}


def median(xs):
    xs = sorted(xs)
    n = len(xs)
    return xs[n // 2] if n % 2 else 0.5 * (xs[n // 2 - 1] + xs[n // 2])


def orchestrate(args) -> int:
    before, foreign_before = machine_state(), foreign_ros_processes()
    rounds, fig5 = [], None
    try:
        with tempfile.TemporaryDirectory(prefix="bench-ros-lockstep-") as tmp:
            tmp = Path(tmp)
            for _ in range(args.repeat):  # pingpong and lockstep back to back, alternating
                meter = CpuMeter()
                pp = measure_pingpong(args, tmp)
                pp["cpu"] = meter.read()
                meter = CpuMeter()
                ls = measure_lockstep(args, tmp)
                ls["cpu"] = meter.read()
                rounds.append({"pingpong": pp, "lockstep": ls,
                               "ratio": ls["lockstep_rate_hz"] / pp["rate_hz"]})
            if args.fig5:
                meter = CpuMeter()
                wall, summary = sling_run(FIG5, args.domain + 2, 900.0)
                fig5 = {"wall_s": wall, "steps": int(summary["steps"]),
                        "outcome": summary.get("outcome"), "mode": summary.get("mode"),
                        "cpu": meter.read()}
    except RunFailed as exc:
        print(f"ros_lockstep: {exc}", file=sys.stderr)
        return 1
    after, foreign_after = machine_state(), foreign_ros_processes()
    pp_rate = median([r["pingpong"]["rate_hz"] for r in rounds])
    ls_rate = median([r["lockstep"]["lockstep_rate_hz"] for r in rounds])
    ratio = ls_rate / pp_rate
    result = {"pingpong_rate_hz": pp_rate, "lockstep_rate_hz": ls_rate, "ratio": ratio}
    if fig5:
        result.update(fig5_wall_s=fig5["wall_s"], fig5_steps=fig5["steps"])
    result.update(ratio_target=RATIO_TARGET, rounds=rounds, fig5=fig5,
                  machine_before=before, machine_after=after,
                  foreign_sling_processes=[foreign_before, foreign_after])
    if args.json:
        print(json.dumps(result))
        return 0
    la = " / ".join(f"{x:.2f}" for x in before["loadavg_1_5_15"])
    la2 = " / ".join(f"{x:.2f}" for x in after["loadavg_1_5_15"])
    print(f"ROS lockstep vs. raw rclpy round trip ({before['cpu_count']} cores; load average "
          f"1/5/15 min {la} before, {la2} after; other sling/ROS python processes running: "
          f"{foreign_before} before, {foreign_after} after)\n")

    def cpu(c):
        return f"{c['others_cores']:.2f} other + {c['ours_cores']:.2f} ours"

    print("| round | measurement | value | detail | CPU cores busy during it |")
    print("|---|---|---|---|---|")
    for i, r in enumerate(rounds, 1):
        pp, ls = r["pingpong"], r["lockstep"]
        print(f"| {i} | pingpong_rate_hz | {pp['rate_hz']:.0f} | {pp['n']} round trips after "
              f"{pp['warmup']} warm-up, {pp['wall_s']:.2f} s; RTT p50 {pp['p50_us']:.0f} µs, "
              f"p99 {pp['p99_us']:.0f} µs, max {pp['max_us'] / 1000:.1f} ms; resends "
              f"{pp['resends']}; domain {args.domain} | {cpu(pp['cpu'])} |")
        print(f"| {i} | lockstep_rate_hz | {ls['lockstep_rate_hz']:.0f} | `sling run` paper_fig4 "
              f"({ls['mode']}, {ls['outcome']}): steps {ls['k_first']}..{ls['k_last']} of "
              f"{ls['k_end']} in {ls['window_s']:.2f} s (JSON steps {ls['steps']}"
              f"{'' if ls['steps'] == ls['k_end'] else ': the supervisor lost states'}; "
              f"first arrivals at a 4th-process "
              f"listener, the 3rd subscriber of sling/joint_states; "
              f"{ls['missing_in_window']} steps unseen); command wall "
              f"{ls['command_wall_s']:.2f} s; domain {ls['domain']} | {cpu(ls['cpu'])} |")
        print(f"| {i} | ratio | {r['ratio']:.2f} | | |")
    if len(rounds) > 1:
        print(f"| median | pingpong_rate_hz | {pp_rate:.0f} | | |")
        print(f"| median | lockstep_rate_hz | {ls_rate:.0f} | | |")
    print(f"| {'median' if len(rounds) > 1 else 'result'} | ratio | {ratio:.2f} | "
          f"lockstep / pingpong; target >= {RATIO_TARGET:g}: "
          f"{'met' if ratio >= RATIO_TARGET else 'NOT met'} | |")
    if fig5:
        print(f"| fig5 | fig5_wall_s | {fig5['wall_s']:.1f} | `sling run` paper_fig5 end to end "
              f"({fig5['mode']}, {fig5['outcome']}); target < {FIG5_TARGET_S:g} s: "
              f"{'met' if fig5['wall_s'] < FIG5_TARGET_S else 'NOT met'}; domain "
              f"{args.domain + 2} | {cpu(fig5['cpu'])} |")
        print(f"| fig5 | fig5_steps | {fig5['steps']} | {fig5['steps'] / fig5['wall_s']:.0f} "
              f"steps per wall second, start-up included | |")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("role", nargs="?", choices=("_echo", "_ping", "_listen"),
                        help=argparse.SUPPRESS)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--fig5", action="store_true",
                        help="also time the Fig. 5 mission through `sling run`")
    parser.add_argument("--domain", type=int, default=90, metavar="ID",
                        help="ROS_DOMAIN_ID of the pingpong; `sling run` uses ID+1 (and ID+2 "
                             "for --fig5)")
    parser.add_argument("--repeat", type=int, default=1, metavar="R",
                        help="alternate pingpong and lockstep R times; report medians")
    parser.add_argument("-n", type=int, default=5000, help="timed round trips (default 5000)")
    parser.add_argument("--warmup", type=int, default=500, help="untimed round trips first")
    parser.add_argument("--match-timeout", type=float, default=20.0, metavar="S")
    parser.add_argument("--run-timeout", type=float, default=120.0, metavar="S")
    parser.add_argument("--lifetime", type=float, default=CHILD_LIFETIME, help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role is not None:
        os.environ.update(ros_env(args.domain))  # also when a role is started by hand
        return {"_echo": role_echo, "_ping": role_ping, "_listen": role_listen}[args.role](args)

    def on_term(signum, frame):  # so that `finally` ends the children
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    return orchestrate(args)


if __name__ == "__main__":
    sys.exit(main())
