"""One mission through the graph: start the nodes, wait until they have found each
other, start the mission, follow it to the supervisor's summary, stop every
process by its PID (the recorder after the nodes it records, the emulated rig
last); the result as a dict."""
from __future__ import annotations

import json
import math
import signal
import tempfile
import threading
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

import yaml

from ..core.config import Mission
from ..core.errors import ConfigError
from ..core.summary import jsonable
from ..core.phases import prepare
from ..core.safety import Prediction, outcome
from ..core.vocabulary import (DRIVER_MODES, DRIVERS, HIL, LOCKSTEP, OUTCOME_ABORTED,
                               OUTCOME_COMPLETE, OUTCOME_DEGRADED, OUTCOME_FAILED,
                               OUTCOME_TRIPPED, RUN_MODES)
from ..drives.rig import COMMAND_DELAY_CYCLES, load_rig
from ..drives.scaling import Scaling
from ..recording.bag import message_counts
from ..nodes import (COMMAND_TIMEOUT, CONTROLLER, DRIVE, NODES, REALTIME_PRIORITY, RECORDER,
                     SIM, SUPERVISOR, command_timeout)
from .processes import (DOMAIN_IDS, EMULATOR, RunError, continue_nodes, dead, graph,
                        graph_params, ros_domain, start_emulator, start_nodes, stop_nodes)
from ..ros import names
from .watcher import GraphWatcher

# Exit codes of `sling run` (its --help, the README and msg_docs say the same).
EXIT_STARTUP, EXIT_TIMEOUT = 2, 3  # a configuration or start-up failure; the --timeout
EXIT_CODES = {OUTCOME_COMPLETE: 0, OUTCOME_TRIPPED: 1, OUTCOME_ABORTED: 1,
              OUTCOME_DEGRADED: 4, OUTCOME_FAILED: 5}
ABORT_WAIT = 10.0  # s for the supervisor's summary after an abort `sling run` asks for
HOLD_WAIT = 10.0  # s for the drivers' measured winch to stop before the controller is stopped
PLANT_GONE = 1.0  # s without a state that ends that wait: drivers that are lost cannot be watched
HOLD_WATCH = 2.0  # s the drivers must hold by themselves once the controller has stopped
LOG_TAIL = 4000  # characters of a failed node's log kept in the result


@dataclass(frozen=True)
class RunOptions:
    """How `run_mission` runs: `mode` one of vocabulary.RUN_MODES; `domain` the ROS
    domain (None: a free one; required in drivers mode); timeouts in wall seconds;
    `node_options` the nodes' own parameters, each to the nodes that declare it
    (None: their defaults); `record` into a new run directory under `runs_dir`."""

    mode: str = LOCKSTEP
    real_time_factor: float = 1.0
    domain: int | None = None
    timeout: float = 3600.0
    startup_timeout: float = 30.0
    node_options: dict | None = None
    record: bool = True
    runs_dir: Path = Path("runs")

    def __post_init__(self):
        """Every option checked before any node starts; RunError names the option as
        `sling run` spells it."""
        if self.mode not in RUN_MODES:
            raise RunError(f"--mode {self.mode!r}: must be one of {', '.join(RUN_MODES)}")
        if self.domain is not None and not (isinstance(self.domain, int)
                                             and DOMAIN_IDS[0] <= self.domain <= DOMAIN_IDS[-1]):
            raise RunError(f"--domain {self.domain!r}: a ROS_DOMAIN_ID is a whole number in "
                           f"[{DOMAIN_IDS[0]}, {DOMAIN_IDS[-1]}]")
        for option, value in (("--timeout", self.timeout),
                              ("--startup-timeout", self.startup_timeout)):
            if not (isinstance(value, (int, float)) and 0.0 < value < math.inf):
                raise RunError(f"{option} {value!r}: must be a finite number of seconds > 0")
        given = {"real_time_factor": self.real_time_factor, **(self.node_options or {})}
        params = {p.name: p for p in (*SIM.params, *DRIVE.params, *SUPERVISOR.params)}
        for name, value in given.items():
            if value is not None:
                try:
                    params[name].check(value)
                except ConfigError as exc:
                    raise RunError(f"--{name.replace('_', '-')}: {exc}") from None
        if self.mode == HIL:
            if not self.rig:
                raise RunError("--mode hil needs --rig FILE: the rig file of the drives")
            try:
                load_rig(self.rig)
            except ConfigError as exc:
                raise RunError(f"--rig: {exc}") from None

    @property
    def rig(self) -> str | None:
        return (self.node_options or {}).get("rig")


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


_SIGNALLED = threading.Event()  # SIGINT or SIGTERM came: `_interrupted` raises it


def _terminate(signum, frame):
    # SIGTERM ends `sling run` like Ctrl-C: the mission aborted, the plant left safe,
    # the nodes stopped, nothing orphaned; further signals wait for that to finish.
    # Raised by the watcher between its rclpy calls, never from inside one: a
    # KeyboardInterrupt inside an executor's wait left it receiving nothing more.
    _ignore_signals()
    _SIGNALLED.set()


def _interrupted() -> None:
    """Raise KeyboardInterrupt once for a signal that has come."""
    if _SIGNALLED.is_set():
        _SIGNALLED.clear()
        raise KeyboardInterrupt


def _ignore_signals() -> None:
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)


def run_mission(ms: Mission, opts: RunOptions, progress: Callable[[float, str], None]
                ) -> tuple[int, dict]:
    """Start the graph, run one mission, leave the plant safe; return (exit code,
    result). The result has an `outcome` once the mission started, an `error` when
    it did not end as planned. SIGINT and SIGTERM abort the mission; once it is
    over they are ignored until the nodes are stopped and the result written."""
    _SIGNALLED.clear()
    before = {sig: signal.signal(sig, _terminate) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        return _run(ms, opts, progress)
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)


def _run(ms: Mission, opts: RunOptions, progress) -> tuple[int, dict]:
    if opts.mode == DRIVERS and opts.domain is None:
        return EXIT_STARTUP, {"error": "--mode drivers needs --domain: the ROS domain the "
                                       "motor drivers are on"}
    run_dir = bag = None
    specs = graph(opts.mode, opts.record)
    with ros_domain(opts.domain) as domain, tempfile.TemporaryDirectory(prefix="sling-run-") as tmp:
        try:
            if opts.record:
                run_dir = new_run_dir(Path(opts.runs_dir), ms.scenario)
                (run_dir / "mission.yaml").write_text(yaml.safe_dump(ms.to_dict(),
                                                                     sort_keys=False))
                bag = run_dir / "bag"
            logs = Path(run_dir or tmp)
            params_path = logs / "params.yaml"
            params_path.write_text(graph_params(ms, opts.mode, opts.real_time_factor,
                                                _node_options(opts), bag, specs).text())
            emulator = None
            if opts.mode == HIL and load_rig(opts.rig).emulated:
                priority = (opts.node_options or {}).get(REALTIME_PRIORITY.name)
                emulator = start_emulator(ms, opts.rig, domain, logs, opts.startup_timeout,
                                          REALTIME_PRIORITY.default if priority is None
                                          else REALTIME_PRIORITY.check(priority))
            procs = start_nodes(specs, params_path, domain, logs)
            if emulator is not None:
                procs.append(emulator)  # stopped after the nodes, as the plant it is
        except OSError as exc:
            raise RunError(f"cannot write the run's files: {exc}") from None
        try:
            code, result = _follow(ms, domain, procs, opts, progress)
        except KeyboardInterrupt:  # before the watcher could abort: the nodes stop now
            code, result = EXIT_CODES[OUTCOME_ABORTED], {"outcome": OUTCOME_ABORTED,
                                                         "error": "interrupted"}
        finally:
            _ignore_signals()  # the plant is safe; stopping and writing are bounded
            # a stopped recorder takes what the others send as they end; a node that
            # commands anything is continued only once its SIGINT is pending (stop_nodes)
            continue_nodes([(n, p) for n, p in procs if n == RECORDER.executable])
            # the nodes first, each ending once the recorder holds all it sent (the
            # drive node leaves the drives held, then disabled); then the recorder,
            # which writes all it holds; the emulated rig last
            codes = stop_nodes([(n, p) for n, p in procs if n not in (RECORDER.executable,
                                                                       EMULATOR)])
            for last in (RECORDER.executable, EMULATOR):
                codes.update(stop_nodes([(n, p) for n, p in procs if n == last]))
        result.update(mode=opts.mode, ros_domain_id=domain, node_exit_codes=codes)
        if bag is not None and codes.get(RECORDER.executable) == 0:
            code = _check_recording(bag, result, code)
        killed = [n for n, c in codes.items() if c == -signal.SIGKILL]
        if killed:
            result["killed_after_grace"] = killed
        failed = [n for n, c in codes.items() if c != 0]  # killed, or ended by an error
        if code == EXIT_STARTUP or failed:
            result["node_logs"] = {n: _tail(logs / f"{n}.log") for n, _ in procs
                                   if code == EXIT_STARTUP or n in failed}
        if run_dir is not None:
            result.update(run_dir=str(run_dir), bag_path=str(bag))
            try:
                (run_dir / "summary.json").write_text(json.dumps(jsonable(result), indent=2))
            except OSError as exc:  # a full disk: the result is still printed
                result["error"] = "; ".join(filter(None, (result.get("error"), (
                    f"summary.json not written: {exc}"))))
        return code, result


def _check_recording(bag: Path, result: dict, code: int) -> int:
    """A bag with fewer states than the supervisor took is a violation (a complete
    mission is then degraded): the middleware can lose a writer's path to a
    recorder the host stalled (msg_docs/interfaces.md, Recording). The exit code."""
    steps = result.get("steps")
    recorded = message_counts(bag).get("/" + names.STATE, 0)
    if steps is None or recorded >= steps:
        return code
    result.setdefault("violations", []).append(
        f"recording incomplete: the bag holds {recorded} states of the {steps} the supervisor took")
    if result.get("outcome") == OUTCOME_COMPLETE:
        result["outcome"] = OUTCOME_DEGRADED
        return code or EXIT_CODES[OUTCOME_DEGRADED]
    return code


def _node_options(opts: RunOptions) -> dict:
    """The nodes' options; in hil mode, unless given, the measured state's resolution
    (core.phases.Resolution) and the load cell's noise from the rig file."""
    options = dict(opts.node_options or {})
    if opts.mode == HIL:
        rig = load_rig(opts.rig)
        scale = Scaling(rig)
        for key, value in (("length_resolution", scale.m_per_winch_count),
                           ("rate_resolution", scale.rad_per_hub_count),
                           ("load_cell_noise", rig.tension["noise"])):
            if options.get(key) is None:
                options[key] = value
    return options


def _tail(path: Path) -> str:
    try:
        return path.read_text(errors="replace")[-LOG_TAIL:]
    except OSError as exc:
        return f"(log unreadable: {exc})"


def _follow(ms: Mission, domain: int, procs, opts: RunOptions, progress) -> tuple[int, dict]:
    """Wait for the graph, start the mission, follow it to its summary and leave the
    plant safe."""
    running = {n for n, _ in procs}
    ours = {spec.name for spec in NODES if spec.executable in running}  # node names
    watcher = GraphWatcher(domain, interrupt=_interrupted)
    try:
        try:
            error = _start(watcher, procs, ours, opts)
        except KeyboardInterrupt:
            error = "interrupted during start-up"
        if error:
            return EXIT_STARTUP, {"error": error}
        if opts.mode in DRIVER_MODES:
            watcher.watch_states()
        started = time.monotonic()
        error, code = None, None
        try:
            error, code = _mission(watcher, procs, started + opts.timeout, progress)
        except KeyboardInterrupt:
            error = "interrupted: the mission was aborted"
        _ignore_signals()  # the mission is over: leaving the plant safe is bounded
        _SIGNALLED.clear()  # (a signal just as it ended: the plant is being left safe anyway)
        # the simulator's watchdog as reported by now (1 Hz): in drivers mode it fires
        # once more, rightly, when the controller is stopped below
        watchdog = int(watcher.simulator.get(names.WATCHDOG_EVENTS_KEY, 0))
        pacing = {k: float(v) for k, v in watcher.simulator.items() if k.startswith(names.PACING_KEY_PREFIX)}
        if error and not any(n == SUPERVISOR.executable for n, _ in dead(procs)):
            watcher.abort_mission()  # the controller holds the sling; the supervisor sums up
            _wait(watcher, lambda: watcher.finished, ABORT_WAIT)
        result = dict(watcher.summary or {})
        result["mission_wall_s"] = wall = time.monotonic() - started  # start to summary
        if "steps" in result:
            result["step_rate_hz"] = result["steps"] / wall if wall > 0 else math.nan
        lost = [n for n, c in dead(procs)]
        if lost:
            error = f"node(s) ended during the mission: {dead(procs)}"
        if opts.mode in DRIVER_MODES:
            result["drivers_hold"] = hold = _leave_drivers_holding(ms, watcher, procs, opts)
            if hold["why_not"]:
                lost.append("the motor drivers' hold")
                error = (error + "; " if error else "") + (
                    f"the motor drivers do not hold the sling: {hold['why_not']}")
        violations = list(result.get("violations", []))
        if watchdog:
            violations.append(f"the simulator's command watchdog fired {watchdog} time(s)")
        if result.get("end_state_missed"):  # the schedule ended, the sling elsewhere
            violations.append(result["end_state_missed"])
        result["violations"] = violations
        if pacing:
            result["pacing"] = pacing  # the realtime simulator's timer, late after boundaries
        if watcher.drives:
            result["drives"] = watcher.drives  # the drive node's last report (hil)
        result["outcome"] = outcome(
            ended=result.get("completed", False) or bool(result.get("end_state_missed")),
            tripped=result.get("outcome") == OUTCOME_TRIPPED,
            aborted=result.get("outcome") == OUTCOME_ABORTED, lost=bool(lost) or
            result.get("outcome") == OUTCOME_FAILED, violations=violations)
        if result["outcome"] is None:  # the supervisor never summed the mission up
            result["outcome"] = OUTCOME_FAILED
            error = (error + "; " if error else "") + "no summary from the supervisor"
        if error:
            result["error"] = error
        return code or EXIT_CODES.get(result["outcome"], EXIT_STARTUP), result
    finally:
        watcher.close()


def _start(watcher: GraphWatcher, procs, ours: set[str], opts: RunOptions) -> str | None:
    """Wait for the graph and start the mission; what went wrong, if anything."""
    deadline = time.monotonic() + opts.startup_timeout
    activated = False
    while True:
        watcher.spin()
        if dead(procs):
            return f"node(s) ended during start-up: {dead(procs)}"
        missing = watcher.missing(ours, opts.mode in DRIVER_MODES)
        if not missing:
            break
        if opts.mode == HIL and not activated:
            activated = True
            error = watcher.bring_up(DRIVE.name, deadline)  # configure, then activate
            if error:
                return error
            continue
        if time.monotonic() > deadline:
            return (f"the graph did not come up on ROS domain {watcher.domain} within "
                    f"{opts.startup_timeout:g} s; missing: {', '.join(missing)}")
    if watcher.drives_error:  # (one reported later trips the mission as it starts)
        return f"the drives stopped before the start: {watcher.drives_error}"
    unanswered = False
    while True:  # the controller may not have discovered the plant yet: it says so
        accepted, message = watcher.start_mission()
        if accepted or (unanswered and message == names.ALREADY_STARTED):
            return None  # (or our earlier request, answered too late, started it)
        unanswered = unanswered or accepted is None
        if time.monotonic() > deadline:
            return f"the controller did not accept the start request: {message}"
        watcher.spin(0.2)


def _mission(watcher: GraphWatcher, procs, deadline: float, progress
             ) -> tuple[str | None, int | None]:
    """Follow the mission to the supervisor's summary: (error, exit code) when it
    ended otherwise."""
    while not watcher.finished:
        watcher.spin()
        progress(watcher.sim_time, watcher.phase)
        if dead(procs):
            return f"node(s) ended during the mission: {dead(procs)}", None
        if time.monotonic() > deadline:
            return (f"mission not finished within the --timeout (sim time "
                    f"{watcher.sim_time:.1f} s, phase {watcher.phase}): aborted"), EXIT_TIMEOUT
    return None, None


def _wait(watcher: GraphWatcher, condition, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        watcher.spin(0.05)
    return True


def _leave_drivers_holding(ms: Mission, watcher: GraphWatcher, procs, opts: RunOptions
                           ) -> dict:
    """Drivers mode: once the measured winch has stopped (the controller holds the
    final state, or the safe hold after a trip or an abort), or no state has come
    for PLANT_GONE (lost drivers: no stop to wait for), stop the controller and
    watch the drivers hold the sling by themselves (their command watchdog, the
    contract's): from when their hold acts, at most a command timeout, the cycle that
    finds it and the drives' own command delay (hil: the rig's backend) after the
    controller's last command, the drives applying that command until then.
    Returns what was seen; `why_not` says why it is not a hold."""
    prediction = Prediction(prepare(ms))
    began = time.monotonic()

    def stopped_or_gone() -> bool:
        arrived, state = watcher.states[-1] if watcher.states else (began, None)
        return (state is not None and prediction.winch_stopped(state)
                or time.monotonic() - arrived > PLANT_GONE)
    _wait(watcher, stopped_or_gone, HOLD_WAIT)
    stop_nodes([(n, p) for n, p in procs if n == CONTROLLER.executable])
    delay = COMMAND_DELAY_CYCLES[load_rig(opts.rig).backend] if opts.rig else 0
    since = time.monotonic() + (1 + delay) * ms.control_period + command_timeout(
        (opts.node_options or {}).get(COMMAND_TIMEOUT.name), ms.control_period)
    _wait(watcher, lambda: time.monotonic() > since + HOLD_WATCH,
          since - time.monotonic() + HOLD_WATCH + 1.0)
    states = watcher.states_since(since)
    why = prediction.not_held(states)
    last = states[-1] if states else None
    return {"why_not": why, "watched_s": HOLD_WATCH, "states": len(states),
            "hub_rate_rad_s": last.theta_dot if last else None,
            "winch_rate_m_s": last.length_rate if last else None}
