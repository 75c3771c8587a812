"""`sling run`: the ROS stack as separate processes, one mission, then a summary.

Starts the simulator, controller, supervisor and recorder of `sling_ros.nodes.NODES`
(the executables `ros2 run` starts) on a ROS domain of its own, waits until they
have found each other, starts the mission, shows sim time and phase, prints the
supervisor's summary and stops every process it started by its PID. In `drivers`
mode the simulator is not started: the motor drivers already serving the state
and command topics on the given domain are the plant.
"""
from __future__ import annotations

import fcntl
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import deque
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path

import yaml

from ..core.errors import SlingError
from ..core.planner import plan
from ..core.simulate import jsonable
from ..nodes import CONTROLLER, NODES, PACKAGE, RECORDER, SIM, SUPERVISOR
from ..ros.runner import DUMP_STACKS

DRAIN_TIMEOUT = 30.0  # s for the recorder to take the last messages after the simulator stops
DRIVERS = "drivers"  # the `--mode` in which external motor drivers replace the simulator

EXIT_COMPLETE, EXIT_TRIP, EXIT_STARTUP, EXIT_TIMEOUT = 0, 1, 2, 3
DOMAINS = range(20, 101)  # ROS_DOMAIN_IDs `sling run` picks from when none is given
STOP_GRACE = 5.0  # s for a node to end on SIGINT before SIGKILL
STACK_DUMP_WAIT = 0.5  # s for a hung node to write its threads' stacks to its log


class RunError(SlingError):
    pass


@contextmanager
def ros_domain(requested: int | None):
    """A ROS_DOMAIN_ID no other `sling run` on this machine holds (a lock per domain)."""
    candidates = [requested] if requested is not None else list(DOMAINS)
    for domain in candidates:
        path = Path(tempfile.gettempdir()) / f"sling-ros-domain-{domain}.lock"
        fh = open(path, "w")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            continue
        try:
            yield domain
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
            fh.close()
        return
    raise RunError(f"no free ROS domain among {candidates[0]}..{candidates[-1]} "
                   "(another `sling run` holds each)")


def executable(name: str) -> str:
    """The node executable: beside this interpreter (a venv), on PATH, or in an
    ament prefix's lib/sling_ros (a colcon install)."""
    here = Path(sys.executable).parent / name
    if here.exists():
        return str(here)
    found = shutil.which(name)
    if found:
        return found
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        candidate = Path(prefix) / "lib" / PACKAGE / name
        if prefix and candidate.exists():
            return str(candidate)
    raise RunError(f"executable {name!r} not found (install the package: pip install -e .)")


def node_environment(domain: int) -> dict[str, str]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    return env


def graph(record: bool, drivers: bool) -> tuple:
    """The nodes `sling run` starts."""
    return tuple(spec for spec in NODES
                 if (record or spec is not RECORDER) and not (drivers and spec is SIM))


def start_nodes(specs, params_path: Path, domain: int, log_dir: Path
                ) -> list[tuple[str, subprocess.Popen]]:
    procs = []
    env = node_environment(domain)
    for spec in specs:
        log = open(log_dir / f"{spec.executable}.log", "w")
        cmd = [executable(spec.executable), "--ros-args", "--params-file", str(params_path)]
        procs.append((spec.executable, subprocess.Popen(cmd, env=env, stdout=log,
                                                        stderr=subprocess.STDOUT)))
    return procs


def stop_nodes(procs: list[tuple[str, subprocess.Popen]]) -> dict[str, int]:
    """SIGINT every node, then SIGKILL what has not ended within STOP_GRACE."""
    for _, p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    deadline = time.monotonic() + STOP_GRACE
    codes = {}
    for name, p in procs:
        try:
            codes[name] = p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:  # hung: have it print where, then kill it
            p.send_signal(DUMP_STACKS)
            time.sleep(STACK_DUMP_WAIT)
            p.kill()
            codes[name] = p.wait()
    return codes


def node_params(ms, mode: str, rtf: float, supervision: dict, bag: Path | None = None,
                specs=NODES) -> dict[str, dict]:
    """The parameters of the nodes in `specs` (the recorder writes to `bag`, by default
    runs/<UTC time>; it stamps on sim time when the simulator is the plant)."""
    from ..ros.params import mission_parameters
    mission = mission_parameters(ms)
    extra = {SIM.name: {"mode": mode, "real_time_factor": float(rtf)},
             SUPERVISOR.name: {k: v for k, v in supervision.items() if v is not None},
             RECORDER.name: {"bag_path": str(bag or ""), "use_sim_time": mode != DRIVERS}}
    return {spec.name: {**mission, **extra.get(spec.name, {})} for spec in specs}


def new_run_dir(runs: Path, scenario: str) -> Path:
    """runs/<UTC timestamp>-<scenario>, made unique within the second."""
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    for n in range(100):
        path = runs / f"{stamp}-{scenario}" if n == 0 else runs / f"{stamp}-{scenario}-{n}"
        try:
            path.mkdir(parents=True)
            return path
        except FileExistsError:
            continue
    raise RunError(f"cannot make a run directory under {runs}")


def _drain(node, procs, seen) -> None:
    """Stop the controller and the simulator, then wait until the recorder's counts of
    their topics stay put over two reports: it has taken every message they sent.
    (Motor drivers go on publishing states; only the commands end with the run.)"""
    import rclpy

    from ..ros import names
    stopped = [(n, p) for n, p in procs if n in (CONTROLLER.executable, SIM.executable)]
    stop_nodes(stopped)
    sim_stopped = any(n == SIM.executable for n, _ in stopped)
    topics = [names.COMMAND] + [names.STATE, names.CLOCK] * sim_stopped
    keys = [names.recorded_count_key(topic) for topic in topics]
    recorder = dict(procs)[RECORDER.executable]
    deadline = time.monotonic() + DRAIN_TIMEOUT
    seen["recorded"].clear()
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
        if recorder.poll() is not None:
            raise RunError(f"the recorder ended (exit {recorder.returncode}) before it had "
                           "taken the last messages")
        counts = [tuple(values.get(k) for k in keys) for values in seen["recorded"]]
        if len(counts) >= 3 and counts[-1] == counts[-2] and None not in counts[-1]:
            return
    raise RunError(f"the recorder did not settle within {DRAIN_TIMEOUT:g} s")


def _missing(node, start, seen: dict, ours: set[str], drivers: bool) -> list[str]:
    """What the graph still lacks before the mission may start. Endpoints are found by
    node name, as a shared domain (drivers mode) may hold other nodes' endpoints too;
    the plant is the simulator or, in drivers mode, any other node, which must
    publish the state reliably (the contract's QoS) for our subscriptions to match."""
    from rclpy.qos import ReliabilityPolicy

    from ..ros import names
    state, command = (node.resolve_topic_name(t) for t in (names.STATE, names.COMMAND))
    pubs = {t: node.get_publishers_info_by_topic(t) for t in (state, command)}
    subs = {t: node.get_subscriptions_info_by_topic(t) for t in (state, command)}

    def has(infos, name: str) -> bool:
        return any(i.node_name == name for i in infos)
    checks = [(f"{CONTROLLER.name}'s start service", start.service_is_ready()),
              (f"{SUPERVISOR.name}'s mode", seen["mode"] is not None),
              (f"{CONTROLLER.name} publishing {command}", has(pubs[command], CONTROLLER.name))]
    checks += [(f"{name} subscribing {state}", has(subs[state], name))
               for name in (CONTROLLER.name, SUPERVISOR.name)]
    if RECORDER.name in ours:  # matched from its side: it records what it receives
        recorder = seen["recorded"][-1] if seen["recorded"] else {}
        checks += [(f"{RECORDER.name} receiving {topic}",
                    int(recorder.get(names.matched_publishers_key(topic), 0)) >= 1)
                   for topic in (state, command)]
    if drivers:
        known = ours | {node.get_name()}
        publishers = [i for i in pubs[state] if i.node_name not in known]
        reliable = [i for i in publishers if i.qos_profile.reliability == ReliabilityPolicy.RELIABLE]
        found = "" if reliable or not publishers else (
            f" reliably (found best effort from {', '.join(i.node_name for i in publishers)})")
        checks += [(f"the motor drivers publishing {state}{found}", bool(reliable)),
                   (f"the motor drivers subscribing {command}",
                    any(i.node_name not in known for i in subs[command]))]
    else:
        checks += [(f"{SIM.name} publishing {state}", has(pubs[state], SIM.name)),
                   (f"{SIM.name} subscribing {command}", has(subs[command], SIM.name))]
    return [what for what, ok in checks if not ok]


def _terminate(signum, frame):
    raise KeyboardInterrupt  # SIGTERM ends `sling run` like Ctrl-C: nodes stopped, nothing orphaned


def run_mission(ms, args, progress) -> tuple[int, dict]:
    """Start the graph, run one mission; return (exit code, result)."""
    from ..ros.params import params_file
    signal.signal(signal.SIGTERM, _terminate)
    pl = plan(ms)
    supervision = {"tension_warn": args.tension_warn, "tension_trip": args.tension_trip,
                   "tension_filter_time": args.tension_filter_time, "trip_action": args.trip_action}
    drivers = args.mode == DRIVERS
    if drivers and args.domain is None:
        return EXIT_STARTUP, {"error": "--mode drivers needs --domain: the ROS domain the "
                                       "motor drivers are on"}
    run_dir = bag = None
    if not args.no_record:
        run_dir = new_run_dir(Path(args.runs_dir), ms.scenario)
        (run_dir / "mission.yaml").write_text(yaml.safe_dump(ms.to_dict(), sort_keys=False))
        bag = run_dir / "bag"
    specs = graph(bag is not None, drivers)
    with ros_domain(args.domain) as domain, tempfile.TemporaryDirectory(prefix="sling-run-") as tmp:
        tmp = Path(run_dir or tmp)
        params_path = tmp / "params.yaml"
        params_path.write_text(params_file(node_params(ms, args.mode, args.real_time_factor,
                                                       supervision, bag, specs)))
        procs = start_nodes(specs, params_path, domain, tmp)
        try:
            code, result = _orchestrate(domain, procs, pl, args, progress)
        finally:
            codes = stop_nodes(procs)
        result.update(mode=args.mode, ros_domain_id=domain, node_exit_codes=codes)
        if run_dir is not None:
            result.update(run_dir=str(run_dir), bag_path=str(bag))
            (run_dir / "summary.json").write_text(json.dumps(jsonable(result), indent=2))
        killed = [n for n, c in codes.items() if c == -signal.SIGKILL]
        if killed:
            result["killed_after_grace"] = killed
        failed = [n for n, c in codes.items() if c != 0]  # killed, or ended by an error
        if code == EXIT_STARTUP or failed:
            result["node_logs"] = {n: (tmp / f"{n}.log").read_text()[-4000:] for n, _ in procs
                                   if code == EXIT_STARTUP or n in failed}
        return code, result


def _orchestrate(domain, procs, pl, args, progress):
    ours = {spec.name for spec in NODES if spec.executable in dict(procs)}  # node names
    os.environ.update(node_environment(domain))
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    from ..ros import names, qos
    rclpy.init(args=[])
    node = Node("sling_run")
    seen = {"summary": None, "phase": "waiting", "mode": None, "sim_time": 0.0,
            "protection": "ok", "recorded": deque(maxlen=10)}  # the recorder's last reports

    def on_diag(msg):
        for st in msg.status:
            values = {kv.key: kv.value for kv in st.values}
            if st.name.endswith(SUPERVISOR.name):
                try:
                    seen["sim_time"] = float(values.get("sim_time_s", "nan"))
                except ValueError:
                    pass
                seen["protection"] = values.get("protection", "ok")
            elif st.name.endswith(RECORDER.name):
                seen["recorded"].append(values)

    node.create_subscription(String, names.SUMMARY, lambda m: seen.update(summary=m.data),
                             qos.LATCHED)
    node.create_subscription(String, names.PHASE, lambda m: seen.update(phase=m.data), qos.LATCHED)
    node.create_subscription(String, names.SUPERVISOR_MODE, lambda m: seen.update(mode=m.data),
                             qos.LATCHED)
    node.create_subscription(DiagnosticArray, names.DIAGNOSTICS, on_diag, qos.DIAGNOSTICS)
    start = node.create_client(Trigger, names.START)
    try:
        deadline = time.monotonic() + args.startup_timeout
        while True:
            rclpy.spin_once(node, timeout_sec=0.1)
            dead = [(n, p.returncode) for n, p in procs if p.poll() is not None]
            if dead:
                return EXIT_STARTUP, {"error": f"node(s) ended during start-up: {dead}"}
            missing = _missing(node, start, seen, ours, args.mode == DRIVERS)
            if not missing:
                break
            if time.monotonic() > deadline:
                return EXIT_STARTUP, {"error": f"the graph did not come up on ROS domain {domain} "
                                               f"within {args.startup_timeout:g} s; missing: "
                                               f"{', '.join(missing)}"}
        future = start.call_async(Trigger.Request())
        rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
        if not future.done() or not future.result().success:
            return EXIT_STARTUP, {"error": "the controller did not accept the start request"}
        started = time.monotonic()
        deadline = started + args.timeout

        def finished():  # complete or aborted; a trip once the hold has taken effect
            if seen["summary"] is None:
                return False
            summary = json.loads(seen["summary"])
            return summary["outcome"] != "tripped" or summary["held"]
        while not finished():
            rclpy.spin_once(node, timeout_sec=0.1)
            progress(seen["sim_time"], seen["phase"])
            dead = [(n, p.returncode) for n, p in procs if p.poll() is not None]
            if dead:
                return EXIT_STARTUP, {"error": f"node(s) ended during the mission: {dead}"}
            if time.monotonic() > deadline:
                return EXIT_TIMEOUT, {"error": f"mission not finished within {args.timeout:g} s "
                                               f"(sim time {seen['sim_time']:.1f} s, phase "
                                               f"{seen['phase']})"}
        summary = json.loads(seen["summary"])
        summary["mission_wall_s"] = wall = time.monotonic() - started  # start to summary
        if RECORDER.name in ours:
            _drain(node, procs, seen)
        summary["step_rate_hz"] = summary["steps"] / wall if wall > 0 else math.nan
        code = EXIT_COMPLETE if summary.get("outcome") == "complete" else EXIT_TRIP
        return code, summary
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
