"""Real processes for the system and fault tests: `sling run` as a user starts it,
a stand-in for motor drivers (the simulator in realtime on a domain of its own),
a probe that reads the plant's own states. Every wait bounded, every process
ended by its PID."""
from __future__ import annotations

import fcntl
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from contextlib import contextmanager
from pathlib import Path

import pytest

from sling_ros.launcher.processes import (DOMAINS, RunError, executable, graph_params,
                                         node_environment, ros_domain)
from sling_ros.nodes import SIM, SUPERVISOR
from tests.conftest import CONFIG, mission

SLING = str(Path(sys.executable).parent / "sling")


def sling_command(config: str, *args: str) -> list[str]:
    if "--runs-dir" not in args:
        args = ("--no-record", *args)
    return [SLING, "run", "--config", str(CONFIG / f"{config}.yaml"), "--json", *args]


def starved(result: dict) -> bool:
    """A run's own report (`sling run --json`, or its summary.json) shows a host that
    starved its loop: states answered late beyond 1 %, the drives' watchdog holding,
    or the supervisor's own timer seeing it not run (an event; in its log when the
    mission never started: once as the drives lost their feedback for as long)."""
    timing, drives = result.get("timing") or {}, result.get("drives") or {}
    stalled = "supervisor stalled: it did not run for"
    return (timing.get("deadline_miss_fraction", 0.0) > 0.01
            or int(drives.get("watchdog_events", 0)) > 0
            or any(e["event"].startswith(stalled) for e in result.get("events") or ())
            or stalled in (result.get("node_logs") or {}).get(SUPERVISOR.executable, ""))


class HostStarved(Exception):
    """The host starved a run before the test's subject (a fault, a signal) was
    reached, as the run's own report shows: that run says nothing of the subject.
    Also a warning, so that the suite's summary says why a test was run again."""

    def __init__(self, why: str):
        super().__init__(why)
        warnings.warn(f"run again, the host starved the run: {why}", stacklevel=2)


# such a run, and only such, is run again, twice at most (pytest -rR lists each rerun)
rerun_if_starved = pytest.mark.flaky(reruns=2, only_rerun=HostStarved)


def ended_early(run: subprocess.Popen, before: str):
    """`sling run` ended before `before`: HostStarved if its report (stdout) shows the
    host starved it, else the test fails with its output."""
    out, err = run.communicate()
    try:
        result = json.loads(out)
    except ValueError:
        result = {}
    said = f"sling run ended (exit {run.returncode}) before {before}"
    if starved(result):
        drives = result.get("drives") or {}
        raise HostStarved(f"{said}: {result.get('outcome')}, {result.get('violations')}, "
                          f"{result.get('error')}; timing {result.get('timing')}; drive "
                          f"watchdog events {drives.get('watchdog_events')}")
    pytest.fail(f"{said}: {out.strip()[-2000:]} {err.strip()[-2000:]}")


def sling_run(config: str, *args: str, timeout: float = 300.0) -> tuple[int, dict]:
    """`sling run --json` to its end: (exit code, its JSON)."""
    out = subprocess.run(sling_command(config, "--timeout", str(timeout - 30), *args),
                         capture_output=True, text=True, timeout=timeout)
    assert out.stdout, out.stderr
    return out.returncode, json.loads(out.stdout)


EXPLICIT = range(1, DOMAINS[0])  # domains `sling run` never picks by itself (0: ROS's default)
_LAST_EXPLICIT = Path(tempfile.gettempdir()) / "sling-test-domain-last"  # across processes too
_reserved: list = [None]  # the lock file reserving this process's explicit domain


def _last_explicit() -> int:
    try:
        return int(_LAST_EXPLICIT.read_text())
    except (OSError, ValueError):
        return EXPLICIT[-1]


def explicit_domain() -> int:
    """A ROS domain for one test: reserved for this process (a lock held until its
    next call or its exit, so a test run beside, CI say, never shares it), free of
    any `sling run` (whose own lock `sling run --domain` then takes), and never
    picked by `sling run` itself. Each call, in any test process, takes the next one
    round the range: a test's processes (a killed one's above all) linger in the graph
    of that domain until their DDS lease ends, and would be foreign to the next test's."""
    if _reserved[0] is not None:
        _reserved[0].close()
        _reserved[0] = None
    for step in range(1, len(EXPLICIT) + 1):
        domain = EXPLICIT[(_last_explicit() - EXPLICIT[0] + step) % len(EXPLICIT)]
        reservation = open(Path(tempfile.gettempdir()) / f"sling-test-domain-{domain}.lock", "w")
        try:
            fcntl.flock(reservation, fcntl.LOCK_EX | fcntl.LOCK_NB)
            with ros_domain(domain):
                pass  # no run holds it
        except (OSError, RunError):
            reservation.close()
            continue
        _reserved[0] = reservation
        _LAST_EXPLICIT.write_text(str(domain))
        return domain
    raise RuntimeError("every explicit test domain is held")


def end(proc: subprocess.Popen, timeout: float = 10.0) -> int:
    """End a process by its PID: SIGCONT (it may be stopped), SIGINT, then SIGKILL."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGCONT)
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


@contextmanager
def drivers(tmp_path: Path, domain: int, name: str = "lab_ideal", rtf: float = 1.0):
    """Motor drivers on `domain`, started apart from `sling run`: the simulator in
    realtime (its command watchdog is the drivers' contract)."""
    params = tmp_path / "drivers.params.yaml"
    params.write_text(graph_params(mission(name), "realtime", rtf, specs=(SIM,)).text())
    proc = subprocess.Popen([executable(SIM.executable), "--ros-args", "--params-file",
                             str(params)], env=node_environment(domain),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        yield proc
    finally:
        end(proc)


def child(parent: subprocess.Popen, executable_name: str, timeout: float = 30.0) -> int:
    """The PID of `parent`'s child process running `executable_name`."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for pid in filter(str.isdigit, os.listdir("/proc")):
            try:
                stat = Path(f"/proc/{pid}/stat").read_text()
                cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
            except OSError:
                continue
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid == parent.pid and executable_name.encode() in cmdline:
                return int(pid)
        time.sleep(0.1)
    raise AssertionError(f"no {executable_name} under PID {parent.pid} within {timeout} s")


def scheduling(pid: int) -> set[tuple[int, int]]:
    """(policy, priority) of every thread of process `pid`, read from outside it."""
    found = set()
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            found.add((os.sched_getscheduler(int(tid)), os.sched_getparam(int(tid)).sched_priority))
        except ProcessLookupError:  # the thread ended meanwhile
            continue
    return found


class Probe:
    """A node of the test's own on `domain` that keeps the plant's states with the
    wall time each arrived (latest sample, best effort: it never slows the plant)."""

    def __init__(self, domain: int, name: str = "fault_probe"):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState

        from sling_ros.ros import convert, names, qos
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.context)
        self.states: list[tuple[float, object]] = []  # (wall time, Sample)
        self.node.create_subscription(
            JointState, names.STATE,
            lambda m: self.states.append((time.monotonic(), convert.state_from_message(m))),
            qos.LATEST)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, condition, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            assert time.monotonic() < deadline, f"timed out waiting for {what}"
            self.executor.spin_once(timeout_sec=0.02)

    def spin_for(self, seconds: float) -> None:
        until = time.monotonic() + seconds
        self.spin_until(lambda: time.monotonic() > until, seconds + 1.0, "time to pass")

    def since(self, wall: float) -> list:
        return [s for t, s in self.states if t >= wall]

    def close(self) -> None:
        import rclpy
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def wait(watcher, condition, timeout: float, what: str) -> None:
    """Spin a GraphWatcher until `condition()`, at most `timeout` s."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        watcher.spin(0.02)


class Graph:
    """Nodes in realtime on a ROS domain of their own, and a GraphWatcher there
    (`realtime_graph`); `codes`: the nodes' exit codes once ended."""

    def __init__(self, domain: int, procs, watcher):
        self.domain, self.procs, self.watcher = domain, procs, watcher
        self.codes: dict[str, int] = {}

    def process(self, spec) -> subprocess.Popen:
        return dict(self.procs)[spec.executable]

    def record_states(self) -> list[tuple[float, object]]:
        """Every state the plant publishes from now on, with the wall time it arrived."""
        from sensor_msgs.msg import JointState

        from sling_ros.ros import convert, names, qos
        states: list[tuple[float, object]] = []
        self.watcher.node.create_subscription(
            JointState, names.STATE,
            lambda m: states.append((time.monotonic(), convert.state_from_message(m))),
            qos.STREAM)
        return states


@contextmanager
def realtime_graph(ms, specs, name: str = "fault_probe", ready=None, options=None):
    """Start `specs` in realtime (rtf 1) on the mission `ms` (with the node `options`
    each declares), wait (bounded) until `ready(watcher)` (default: the watcher sees
    the loop's nodes matched, as `sling run` waits before a start), and end them by
    PID on the way out."""
    from sling_ros.core.vocabulary import REALTIME
    from sling_ros.launcher.processes import start_nodes, stop_nodes
    from sling_ros.launcher.watcher import GraphWatcher
    with ros_domain(None) as domain, tempfile.TemporaryDirectory(prefix="sling-graph-") as tmp:
        params = Path(tmp) / "params.yaml"
        params.write_text(graph_params(ms, REALTIME, 1.0, options, specs=specs).text())
        procs = start_nodes(specs, params, domain, Path(tmp))
        graph = Graph(domain, procs, GraphWatcher(domain, name=name))
        try:
            ready = ready or (lambda w: not w.missing({s.name for s in specs}, False))
            wait(graph.watcher, lambda: ready(graph.watcher), 30.0, "the graph")
            yield graph
        finally:
            graph.watcher.close()
            graph.codes.update(stop_nodes(procs))


def assert_held(states: list, rate: float | None = None, rel: float = 1e-3,
                least: int = 10) -> None:
    """The plant's own states (at least `least` of them) show the safe hold: the
    winch still, the length steady, the hub rate steady (at `rate` if given)."""
    assert len(states) >= least, f"only {len(states)} states"
    assert all(s.state.length_rate == 0.0 for s in states), "the winch turns"
    assert states[-1].state.length == states[0].state.length
    held = states[0].state.theta_dot if rate is None else rate
    assert held > 0.0
    drift = max(abs(s.state.theta_dot - held) for s in states)
    assert drift <= rel * held, f"hub rate not held: {held} drifted by {drift}"


def assert_clean_exits(result: dict) -> None:
    """Every node of `sling run` ended by itself with 0; if not, the failure shows the
    nodes' whole logs (a hung node's stack dump among them), untruncated."""
    codes = result["node_exit_codes"]
    if any(c != 0 for c in codes.values()):
        logs = "\n".join(f"--- {n} (exit {codes.get(n)}):\n{log}"
                          for n, log in result.get("node_logs", {}).items())
        pytest.fail(f"node exit codes {codes}\n{logs}", pytrace=False)
