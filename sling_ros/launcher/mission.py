"""One mission through the graph: start the nodes, wait until they have found each
other, start the mission, follow it to the supervisor's summary, drain the
recorder, stop every process by its PID; the result as a dict."""
from __future__ import annotations

import json
import math
import signal
import tempfile
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

import yaml

from ..core.config import Mission
from ..core.errors import ConfigError
from ..core.summary import jsonable
from ..core.vocabulary import DRIVERS, LOCKSTEP, OUTCOME_COMPLETE, RUN_MODES
from ..nodes import NODES, RECORDER, SIM, SUPERVISOR
from .processes import (DOMAIN_IDS, RunError, dead, graph, graph_params, ros_domain,
                        start_nodes, stop_nodes)
from .watcher import GraphWatcher

EXIT_COMPLETE, EXIT_TRIP, EXIT_STARTUP, EXIT_TIMEOUT = 0, 1, 2, 3
DRAIN_TIMEOUT = 30.0  # s for the recorder to take the last messages after the simulator stops
LOG_TAIL = 4000  # characters of a failed node's log kept in the result


@dataclass(frozen=True)
class RunOptions:
    """How `run_mission` runs: `mode` one of vocabulary.RUN_MODES; `domain` the ROS
    domain (None: a free one; required in drivers mode); timeouts in wall seconds;
    `supervision` the supervisor's own parameters (None: its defaults); `record`
    into a new run directory under `runs_dir`."""

    mode: str = LOCKSTEP
    real_time_factor: float = 1.0
    domain: int | None = None
    timeout: float = 3600.0
    startup_timeout: float = 30.0
    supervision: dict | None = None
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
        given = {"real_time_factor": self.real_time_factor, **(self.supervision or {})}
        params = {p.name: p for p in (*SIM.params, *SUPERVISOR.params)}
        for name, value in given.items():
            if value is not None:
                try:
                    params[name].check(value)
                except ConfigError as exc:
                    raise RunError(f"--{name.replace('_', '-')}: {exc}") from None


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


def _terminate(signum, frame):
    raise KeyboardInterrupt  # SIGTERM ends `sling run` like Ctrl-C: nodes stopped, nothing orphaned


def run_mission(ms: Mission, opts: RunOptions, progress: Callable[[float, str], None]
                ) -> tuple[int, dict]:
    """Start the graph, run one mission; return (exit code, result)."""
    signal.signal(signal.SIGTERM, _terminate)
    if opts.mode == DRIVERS and opts.domain is None:
        return EXIT_STARTUP, {"error": "--mode drivers needs --domain: the ROS domain the "
                                       "motor drivers are on"}
    run_dir = bag = None
    if opts.record:
        run_dir = new_run_dir(Path(opts.runs_dir), ms.scenario)
        (run_dir / "mission.yaml").write_text(yaml.safe_dump(ms.to_dict(), sort_keys=False))
        bag = run_dir / "bag"
    specs = graph(opts.mode, opts.record)
    with ros_domain(opts.domain) as domain, tempfile.TemporaryDirectory(prefix="sling-run-") as tmp:
        logs = Path(run_dir or tmp)
        params_path = logs / "params.yaml"
        params_path.write_text(graph_params(ms, opts.mode, opts.real_time_factor,
                                            opts.supervision, bag, specs).text())
        procs = start_nodes(specs, params_path, domain, logs)
        try:
            code, result = _follow(domain, procs, opts, progress)
        finally:
            codes = stop_nodes(procs)
        result.update(mode=opts.mode, ros_domain_id=domain, node_exit_codes=codes)
        if run_dir is not None:
            result.update(run_dir=str(run_dir), bag_path=str(bag))
            (run_dir / "summary.json").write_text(json.dumps(jsonable(result), indent=2))
        killed = [n for n, c in codes.items() if c == -signal.SIGKILL]
        if killed:
            result["killed_after_grace"] = killed
        failed = [n for n, c in codes.items() if c != 0]  # killed, or ended by an error
        if code == EXIT_STARTUP or failed:
            result["node_logs"] = {n: (logs / f"{n}.log").read_text()[-LOG_TAIL:] for n, _ in procs
                                   if code == EXIT_STARTUP or n in failed}
        return code, result


def _follow(domain: int, procs, opts: RunOptions, progress) -> tuple[int, dict]:
    """Wait for the graph, start the mission and follow it to its summary."""
    running = {n for n, _ in procs}
    ours = {spec.name for spec in NODES if spec.executable in running}  # node names
    watcher = GraphWatcher(domain)
    try:
        deadline = time.monotonic() + opts.startup_timeout
        while True:
            watcher.spin()
            if dead(procs):
                return EXIT_STARTUP, {"error": f"node(s) ended during start-up: {dead(procs)}"}
            missing = watcher.missing(ours, opts.mode == DRIVERS)
            if not missing:
                break
            if time.monotonic() > deadline:
                return EXIT_STARTUP, {"error": f"the graph did not come up on ROS domain {domain} "
                                               f"within {opts.startup_timeout:g} s; missing: "
                                               f"{', '.join(missing)}"}
        if not watcher.start_mission():
            return EXIT_STARTUP, {"error": "the controller did not accept the start request"}
        started = time.monotonic()
        deadline = started + opts.timeout
        while not watcher.finished:
            watcher.spin()
            progress(watcher.sim_time, watcher.phase)
            if dead(procs):
                return EXIT_STARTUP, {"error": f"node(s) ended during the mission: {dead(procs)}"}
            if time.monotonic() > deadline:
                return EXIT_TIMEOUT, {"error": f"mission not finished within {opts.timeout:g} s "
                                               f"(sim time {watcher.sim_time:.1f} s, phase "
                                               f"{watcher.phase})"}
        summary = dict(watcher.summary)
        summary["mission_wall_s"] = wall = time.monotonic() - started  # start to summary
        if RECORDER.executable in running:
            watcher.drain(procs, DRAIN_TIMEOUT)
        summary["step_rate_hz"] = summary["steps"] / wall if wall > 0 else math.nan
        code = EXIT_COMPLETE if summary.get("outcome") == OUTCOME_COMPLETE else EXIT_TRIP
        return code, summary
    finally:
        watcher.close()
