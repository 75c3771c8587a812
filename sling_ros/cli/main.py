"""`sling`: plan, simulate and run missions from a mission file.

    sling plan     --config FILE [--set key=value]... [--json]
    sling simulate --config FILE [--set key=value]... [--json] [--continuous]
                   [--extend SECONDS] [--plot FILE.png] [--csv FILE]
    sling run      --config FILE [--set key=value]... [--json] [--mode lockstep|realtime]
    sling report   [RUN_OR_BAG] [--out DIR] [--compare] [--layout full|paper] [--json]
    sling replay   RUN_OR_BAG [--config FILE] [--set key=value]... [--tolerance X] [--ros]
    sling study    --config FILE --vary KEY=DIST... [--runs N] [--seed S] [--workers W]
                   [--dask ADDRESS] [--out DIR] [--json]
    sling optimize --config FILE [--tension-limit N] [--workers W] [--out FILE.yaml] [--json]
    sling params   --config FILE [--set key=value]...    (a ROS params file)
    sling emulate  --config FILE --rig FILE
    sling param    KEY=VALUE... --domain ID   (the supervisor's limits, while it runs)
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from ..core.config import Mission, check_simulated, load_mission, parse_override
from ..core.errors import ConfigError, SlingError
from ..core.phases import prepare
from ..core.schema import REQUIRED
from ..core.simulate import COLUMNS, UNITS, Run, simulate, simulate_continuous
from ..core.summary import jsonable
from ..core.timebase import on_grid
from ..core.vocabulary import LOCKSTEP, PHASES, RUN_MODES, SIM_MODES
from ..nodes import REALTIME_PRIORITY
from .optimize import add_optimize_command
from .report import LAYOUTS
from .study import add_study_command
from .text import fmt_si, fmt_time


def _mission_args(parser: argparse.ArgumentParser, json: bool = True) -> None:
    parser.add_argument("--config", required=True, metavar="FILE", help="mission YAML file")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override one mission key (repeatable); the value is YAML")
    if json:
        parser.add_argument("--json", action="store_true", help="print one JSON object")


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Help that shows each option's default (unless it says it already, or the
    option has none: a flag, a repeatable option, one whose absence means derived)."""

    def _get_help_string(self, action):
        text = action.help or ""
        nothing = (action.default is None or action.default is False or action.default == []
                   or action.default is argparse.SUPPRESS)  # (0.0 == False: not `in`)
        if "(default:" in text or nothing or not action.option_strings:
            return text
        return f"{text} (default: %(default)s)"


def output_file(path: str | None, what: str, suffixes: tuple[str, ...] = ()) -> Path | None:
    """An output file option checked before any work: its type, and a place it can be
    written (the directories it needs are made when it is written)."""
    if path is None:
        return None
    file = Path(path)
    if file.is_dir():
        raise SlingError(f"{what} {path}: is a directory; give a file name")
    if suffixes and file.suffix.lower() not in suffixes:
        raise SlingError(f"{what} {path}: must end in one of {', '.join(suffixes)}")
    writable_place(file.parent, what, path)
    return file


def output_dir(path: str | None, what: str) -> Path | None:
    """An output directory option checked before any work."""
    if path is None:
        return None
    directory = Path(path)
    if directory.exists() and not directory.is_dir():
        raise SlingError(f"{what} {path}: is a file, not a directory")
    writable_place(directory, what, path)
    return directory


def writable_place(directory: Path, what: str, given: str) -> None:
    existing = directory.absolute()
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise SlingError(f"{what} {given}: {existing} is not a directory this user can write in")


def figure_types() -> tuple[str, ...]:
    """The file types matplotlib writes (.png, .svg, .pdf, ...)."""
    from matplotlib.backend_bases import FigureCanvasBase
    return tuple(f".{ext}" for ext in FigureCanvasBase.get_supported_filetypes())


def load(args) -> Mission:
    return load_mission(args.config, dict(parse_override(s) for s in args.set))


def print_json(obj) -> None:
    print(json.dumps(jsonable(obj), indent=2))


def phase_table(phases: list[dict]) -> str:
    rows = [f"  {'phase':<14}{'start':>24}{'duration':>24}{'motor energy':>16}"]
    for p in phases:
        energy = fmt_si(p["input_energy_J"], "J") if "input_energy_J" in p else ""
        rows.append(f"  {p['name']:<14}{fmt_time(p['start_s']):>24}"
                    f"{fmt_time(p['duration_s']):>24}{energy:>16}")
    return "\n".join(rows)


def cmd_plan(args) -> int:
    ms = load(args)
    pl = prepare(ms).plan
    out = {
        "scenario": ms.scenario,
        "unlimited_power": ms.unlimited_power,
        "control_period_s": ms.control_period,
        "mission_time_s": on_grid(pl.mission_time),
        "phases": [{"name": p.name, "start_s": on_grid(p.start), "duration_s": on_grid(p.duration)}
                   for p in pl.phases],
        "deploy_alpha_rad_s2": pl.deploy_alpha,
        "final_spin_accel_rad_s2": pl.final_spin_accel if ms.has_final_spin else None,
        "final_spin_accel_bound_rad_s2": pl.final_spin_accel_bound,
        "nominal_tension_N": pl.nominal_tension,
        **pl.extras,
    }
    if args.json:
        print_json(out)
        return 0
    power = "unlimited power" if ms.unlimited_power else f"P = {fmt_si(ms.power_limit, 'W')}"
    print(f"Plan: scenario {ms.scenario}, {power} (analytic)")
    print(phase_table(out["phases"]))
    print(f"  mission time      {fmt_time(pl.mission_time)}")
    print(f"  nominal tension   {fmt_si(pl.nominal_tension, 'N')}")
    print(f"  Eq. 18 bound      {pl.final_spin_accel_bound:.4g} rad/s^2")
    for key, value in pl.extras.items():
        print(f"  {key + ' ':<18}{value:.6g}")  # (a long key still gets its space)
    return 0


class ProgressBar:
    """Sim-time progress on a terminal (stderr), silent when not a terminal."""

    def __init__(self, total: float, stream=sys.stderr, width: int = 30):
        self.total, self.stream, self.width = max(total, 1e-9), stream, width
        self.enabled = stream.isatty()

    def __call__(self, t: float, phase: str) -> None:
        if not self.enabled:
            return
        frac = min(1.0, t / self.total)
        bar = "#" * int(frac * self.width)
        self.stream.write(f"\r  [{bar:<{self.width}}] {frac:5.1%}  t = {fmt_time(t):<24}{phase:<14}")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\r" + " " * (self.width + 60) + "\r")
            self.stream.flush()


def summary_text(summary: dict, title: str) -> str:
    lines = [title, phase_table(summary["phases"]),
             f"  mission time      {fmt_time(summary['mission_time_s'])}"
             + ("" if summary["completed"] else "   (NOT COMPLETED)"),
             f"  peak tension      {fmt_si(summary['peak_tension_N'], 'N')} at "
             f"{fmt_time(summary['peak_tension_time_s'])}",
             f"  nominal tension   {fmt_si(summary['nominal_tension_N'], 'N')}",
             f"  final hub rate    {summary['final_hub_rate_rad_s']:.6g} rad/s, "
             f"length {fmt_si(summary['final_length_m'], 'm')}",
             f"  kinetic energy    {fmt_si(summary['final_kinetic_energy_J'], 'J')}",
             f"  input energy      {fmt_si(summary['input_energy_J'], 'J')}",
             f"  tether braking    {fmt_si(summary['tether_braking_energy_J'], 'J')}"]
    if summary.get("slack"):  # the supervisor's summary has none: it trips on slack instead
        label = "SLACK" if summary["slack"].get("angle_rad") is None else "WRAPPED"
        lines.append(f"  {label:<18}{summary['slack']['reason']}")
    if summary.get("end_state_missed"):
        lines.append(f"  NOT AT END STATE  {summary['end_state_missed']}")
    return "\n".join(lines)


def write_csv(run: Run, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        # units in the names, as in the JSON keys (theta_dot_rad_s like final_hub_rate_rad_s)
        w.writerow([f"{c}_{UNITS[c].replace('/', '_').replace('*', '_')}" if UNITS[c] else c
                    for c in COLUMNS])
        cols = [run.series[c] for c in COLUMNS]
        for row in zip(*cols):
            w.writerow([*(f"{v:.12g}" for v in row[:-1]), PHASES[int(row[-1])]])


def cmd_simulate(args) -> int:
    ms = load(args)
    check_simulated(ms)
    if args.extend < 0 or not math.isfinite(args.extend):
        raise SlingError(f"--extend {args.extend}: must be a finite number of seconds >= 0")
    plot = output_file(args.plot, "--plot", figure_types()) if args.plot else None
    csv_file = output_file(args.csv, "--csv", (".csv",))
    setup = prepare(ms)
    bar = ProgressBar(setup.plan.mission_time + args.extend)
    try:
        if args.continuous:
            run = simulate_continuous(setup, extend=args.extend)
        else:
            run = simulate(setup, extend=args.extend, progress=bar)
    finally:
        bar.close()
    work = ({"solver_evaluations": run.evaluations} if args.continuous else {"steps": run.steps})
    summary = dict(run.summary, method=run.method, **work)
    if csv_file:
        write_csv(run, csv_file)
    if plot:
        power = "unlimited power" if ms.unlimited_power else f"P = {fmt_si(ms.power_limit, 'W')}"
        plot_mission_for(run, plot, f"Scenario {ms.scenario}, {power} — {run.method}, "
                                    f"control period {ms.control_period:g} s")
    if args.json:
        print_json(summary)
    else:
        work_text = (f"{run.evaluations} solver evaluations" if args.continuous
                     else f"{run.steps} steps")
        print(summary_text(summary, f"Simulation ({run.method}): scenario {ms.scenario}, "
                                    f"control period {ms.control_period:g} s, {work_text}"))
        for label, value in (("figure", args.plot), ("csv", args.csv)):
            if value:
                print(f"  {label:<18}{value}")
    return 0 if summary["completed"] else 1


def plot_mission_for(run: Run, path, title: str) -> None:
    from .figures import plot_mission  # matplotlib only when a figure is asked for
    plot_mission(run.series, run.summary["phases"], path, title)


EXIT_CODES_TEXT = """exit codes (the outcome in the JSON and the summary says the same):
  0  complete: the end state reached, no trip, no watchdog event, deadline misses in bounds
  1  tripped or aborted (Ctrl-C and SIGTERM abort: the plant is left held)
  2  a configuration or start-up failure
  3  --timeout reached (the mission aborted)
  4  degraded: the end state reached, with the violations listed
  5  failed: a node or the plant lost, or the motor drivers not holding at the end"""


METAVARS = {"s": "SECONDS", "": "X"}


def node_options():
    """The nodes' own parameters `sling run` offers as options (mode and the real-time
    factor have options of their own)."""
    from ..nodes import DRIVE, SIM, SUPERVISOR
    seen = {"mode", "real_time_factor"}
    for param in (*SIM.params, *DRIVE.params, *SUPERVISOR.params):
        if param.name not in seen:
            seen.add(param.name)
            yield param


def cmd_run(args) -> int:
    from ..launcher.mission import RunOptions, run_mission  # rclpy only when ROS is asked for
    ms = load(args)
    if args.mode in SIM_MODES:
        check_simulated(ms)
    opts = RunOptions(  # checks every option: a bad one stops the run before any node starts
        mode=args.mode, real_time_factor=args.real_time_factor, domain=args.domain,
        timeout=args.timeout, startup_timeout=args.startup_timeout,
        node_options={p.name: getattr(args, p.name) for p in node_options()},
        record=not args.no_record, runs_dir=Path(args.runs_dir))
    bar = ProgressBar(prepare(ms).plan.mission_time)
    try:
        code, result = run_mission(ms, opts, bar)
    finally:
        bar.close()
    if args.json:
        print_json(result)
        return code
    if "error" in result:
        print(f"sling run: {result['error']}", file=sys.stderr)
    if result.get("killed_after_grace"):
        print(f"sling run: killed after ignoring SIGINT: {', '.join(result['killed_after_grace'])} "
              "(their threads' stacks are in the logs below)", file=sys.stderr)
    for name, log in result.get("node_logs", {}).items():
        if log.strip():
            print(f"--- {name} ---\n{log.rstrip()}", file=sys.stderr)
    if "error" not in result:
        print(summary_text(result, f"ROS run ({args.mode}, domain {result['ros_domain_id']}): "
                                   f"scenario {ms.scenario}, {result['steps']} steps, "
                                   f"outcome {result['outcome']}"))
        timing = result.get("timing") or {}
        if timing.get("answered"):
            print(f"  state -> command  p50 {timing['latency_p50_ms']:.3g} ms, p99 "
                  f"{timing['latency_p99_ms']:.3g} ms, max {timing['latency_max_ms']:.3g} ms; "
                  f"{timing['deadline_misses']} of {timing['states']} states late or unanswered")
        drives = result.get("drives")
        if drives and "sync_to_command_p50_ms" in drives:
            print(f"  SYNC -> command   p50 {drives['sync_to_command_p50_ms']} ms, p99 "
                  f"{drives['sync_to_command_p99_ms']} ms; cycle jitter p99 "
                  f"{drives['cycle_jitter_p99_ms']} ms; {drives['missed_cycles']} of "
                  f"{drives['cycles']} cycles missed feedback")
        for violation in result.get("violations", []):
            print(f"  violation         {violation}")
        hold = result.get("drivers_hold")
        if hold:
            print(f"  drivers after     {hold['why_not'] or 'holding'} (watched "
                  f"{hold['watched_s']:g} s)")
        if result.get("run_dir"):
            print(f"  run directory     {result['run_dir']}  (bag: {result['bag_path']})")
        for event in result.get("events", []):
            print(f"  event at {fmt_time(event['t_s'] if event['t_s'] is not None else math.nan):>14}  "
                  f"{event['event']}")
    return code


def cmd_emulate(args) -> int:
    from ..drives.rig import ROS2_CONTROL, load_rig
    from ..drives.serve import serve
    rig = load_rig(args.rig)
    if rig.backend != ROS2_CONTROL and rig.bus["interface"] != "remote":
        raise ConfigError(f"{args.rig}: bus.interface = {rig.bus['interface']!r}: the emulator "
                          "serves a remote bus (ws://127.0.0.1:<port>/)")
    serve(rig, load(args), priority=REALTIME_PRIORITY.check(args.realtime_priority))
    return 0


def newest_run(runs_dir: Path) -> Path:
    """The newest run directory `sling run` made in `runs_dir` (named by UTC time)."""
    runs = sorted(d for d in runs_dir.glob("*") if (d / "bag").is_dir()) if runs_dir.is_dir() else []
    if not runs:
        raise SlingError(f"no run directory in {runs_dir}/: give RUN_OR_BAG, or record a run "
                         "with sling run")
    return runs[-1]


def cmd_report(args) -> int:
    from .report import described, percent, report
    formats = tuple(f".{f.strip().lstrip('.').lower()}" for f in args.formats.split(","))
    unknown = [f for f in formats if f not in figure_types()]
    if unknown or not formats:
        raise SlingError(f"--formats {args.formats}: {', '.join(unknown) or 'none given'}; "
                         f"matplotlib writes {', '.join(t.lstrip('.') for t in figure_types())}")
    run = Path(args.run) if args.run else newest_run(Path(args.runs_dir))
    result = report(run, output_dir(args.out, "--out"), args.compare, args.layout, formats)
    if args.json:
        print_json(result)
        return 0
    s = result["summary"]
    print(summary_text(s, f"Report of {result['bag_path']}: scenario {s['scenario']}"))
    for name, d in result.get("differences", {}).items():
        print(f"  {described(name)[0]:<28} run {d['run']:<14.6g} offline {d['offline']:<14.6g} "
              f"difference {d['difference']:<11.3g} {percent(d['relative'])}")
    for path in result["files"]:
        print(f"  wrote {path}")
    return 0


def cmd_replay(args) -> int:
    import yaml

    from ..nodes import CONTROLLER
    from ..recording.reader import read_run
    from ..recording.replay import ControllerSettings, in_process, replay
    from .report import locate
    if not args.tolerance >= 0.0:
        raise SlingError(f"--tolerance {args.tolerance}: must be a number >= 0")
    if args.set and not args.config:
        raise SlingError("--set changes the mission of --config: give --config FILE too")
    bag, run_dir = locate(Path(args.run))
    run = read_run(bag)
    mission = load(args) if args.config else run.mission
    params = run_dir / "params.yaml" if run_dir else None
    controller = {}
    if params is not None and params.is_file():  # the controller's parameters of the run
        block = yaml.safe_load(params.read_text()).get(CONTROLLER.name) or {}
        controller = block.get("ros__parameters") or {}
    if args.ros:
        from ..launcher.replay import controller_over_ros
        with controller_over_ros(mission, controller) as loop:
            result = replay(run, loop, args.tolerance)
    else:
        result = replay(run, in_process(mission, ControllerSettings.of(mission, controller)),
                        args.tolerance)
    result.update(bag_path=str(bag), mission="the bag's" if not args.config else args.config,
                  controller="the controller node over ROS" if args.ros
                  else "the controller's loop in process")
    if args.json:
        print_json(result)
    else:
        print(f"Replay of {bag} with {result['mission']} mission, {result['controller']}: "
              f"{result['compared']} commands compared; tolerance {args.tolerance:g} x each "
              "channel's peak")
        print(f"  {'channel':<12}{'peak recorded':>16}{'max |diff|':>14}{'relative':>11}"
              f"{'at t (s)':>12}{'RMS':>12}{'beyond':>8}")
        for name, c in result["channels"].items():
            at = "—" if c["at_t_s"] is None else f"{c['at_t_s']:.6g}"
            print(f"  {name:<12}{c['peak_recorded']:>12.6g} {c['unit']:<4}"
                  f"{c['max_abs_difference']:>13.3g}{c['max_rel_difference']:>11.3g}{at:>12}"
                  f"{c['rms_difference']:>12.3g}{c['beyond_tolerance']:>8}")
        print(f"  states the recording left unanswered: {result['unanswered_in_recording']}; "
              f"answered then, refused now: {result['refused_in_replay']}")
        print("  within tolerance" if result["within_tolerance"] else "  DIFFERS")
    return 0 if result["within_tolerance"] else 1


def cmd_params(args) -> int:
    """The ROS params file of a mission (every node, every key resolved)."""
    from ..launcher.processes import graph, graph_params
    ms = load(args)
    sys.stdout.write(graph_params(ms, args.mode, specs=graph(args.mode, record=True)).text())
    return 0


EXIT_CODES_OFFLINE = """exit codes:
  0  done (simulate: the mission completed)
  1  simulate: the mission did not complete within its time limit
  2  a configuration error (named on stderr; with --json, an object with an "error" field)"""


def package_version() -> str:
    try:
        return version("sling_ros")
    except PackageNotFoundError:  # run from a source tree that is not installed
        return "unknown (not installed)"


def runtime_params():
    """The supervisor's parameters settable while it runs."""
    from ..nodes import SUPERVISOR
    return {p.name: p for p in SUPERVISOR.params if p.runtime}


def cmd_param(args) -> int:
    """Set the supervisor's run-time limits on a running mission."""
    from ..core.config import read_yaml
    from ..launcher.processes import DOMAIN_IDS
    from ..nodes import SUPERVISOR
    settable = runtime_params()
    values = {}
    for text in args.assignments:
        key, sep, raw = text.partition("=")
        if not sep or key not in settable:
            raise ConfigError(f"{text!r}: expected KEY=VALUE with KEY one of {', '.join(settable)}")
        value = settable[key].check(read_yaml(raw))
        if value is None:
            raise ConfigError(f"{text!r}: give a value (null, derived, is for the start only)")
        values[key] = float(value) if settable[key].kind is float else value
    if not DOMAIN_IDS[0] <= args.domain <= DOMAIN_IDS[-1]:
        raise ConfigError(f"--domain {args.domain}: a ROS_DOMAIN_ID is a whole number in "
                          f"[{DOMAIN_IDS[0]}, {DOMAIN_IDS[-1]}]")
    if not 0.0 < args.timeout < math.inf:
        raise ConfigError(f"--timeout {args.timeout}: must be a finite number of seconds > 0")
    from ..launcher.watcher import GraphWatcher  # rclpy only when ROS is asked for
    watcher = GraphWatcher(args.domain, name="sling_param")
    try:
        done, why = watcher.set_parameters(SUPERVISOR.name, values, args.timeout)
    finally:
        watcher.close()
    if not done:
        raise SlingError(f"{SUPERVISOR.name} refused: {why}" if done is False else why)
    if args.json:
        print_json({"node": SUPERVISOR.name, "set": values})
    else:
        print(f"{SUPERVISOR.name}: " + ", ".join(f"{k} = {v}" for k, v in values.items()))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sling", description=__doc__.split("\n\n")[0],
                                     epilog="sling COMMAND --help: a command's options, their "
                                            "defaults and its exit codes")
    parser.add_argument("--version", action="version", version=f"sling {package_version()}")
    sub = parser.add_subparsers(dest="command", required=True)

    def command(name: str, help: str, epilog: str = EXIT_CODES_OFFLINE):
        return sub.add_parser(name, help=help, description=help, epilog=epilog,
                              formatter_class=HelpFormatter)
    p = command("plan", "analytic phase and mission times")
    _mission_args(p)
    p.set_defaults(func=cmd_plan)
    p = command("simulate", "offline closed-loop run (or --continuous reference)")
    _mission_args(p)
    p.add_argument("--continuous", action="store_true",
                   help="continuous-time reference run (solve_ivp) instead of the sampled loop")
    p.add_argument("--extend", type=float, default=0.0, metavar="SECONDS",
                   help="run on after the mission, holding final rate and length")
    p.add_argument("--plot", metavar="FILE.png", help="write the paper-style figure (PNG, SVG, "
                                                       "PDF: by its suffix)")
    p.add_argument("--csv", metavar="FILE.csv", help="write the time series (SI units, named in "
                                                     "the header)")
    p.set_defaults(func=cmd_simulate)
    add_study_command(command)
    add_optimize_command(command)
    p = command("run", "run the ROS stack (simulator or drivers, controller, supervisor, "
                       "recorder)", epilog=EXIT_CODES_TEXT)
    _mission_args(p)
    p.add_argument("--mode", choices=RUN_MODES, default=LOCKSTEP,
                   help="lockstep or realtime: the simulator is the plant; drivers: no "
                        "simulator, the motor drivers on --domain are; hil: sling_drive_node "
                        "on the --rig file's drives (their emulator started if it says "
                        "emulated: true)")
    p.add_argument("--real-time-factor", type=float, default=1.0, metavar="X",
                   help="realtime mode: sim seconds per wall second")
    p.add_argument("--domain", type=int, default=None, metavar="ID",
                   help="ROS_DOMAIN_ID (default: a free one of 20-100, locked for the run)")
    p.add_argument("--timeout", type=float, default=3600.0, metavar="SECONDS",
                   help="wall-clock limit of the mission")
    p.add_argument("--startup-timeout", type=float, default=30.0, metavar="SECONDS",
                   help="wall-clock limit for the nodes to come up and match each other")
    for param in node_options():  # the nodes' own parameters (sling_ros.nodes)
        p.add_argument(f"--{param.name.replace('_', '-')}", default=None,
                       **({"choices": param.choices} if param.choices else
                          {"type": str if param.kind is str else float}),
                       metavar=None if param.choices else METAVARS.get(param.unit, param.unit),
                       help=f"{param.description} (default: " + (
                           "none" if param.default is REQUIRED else
                           "derived" if param.default is None else f"{param.default}") + ")")
    p.add_argument("--no-record", action="store_true",
                   help="do not record the run (default: a rosbag2 bag in the run directory)")
    p.add_argument("--runs-dir", default="runs", metavar="DIR",
                   help="where run directories <UTC time>-<scenario>/ are made")
    p.set_defaults(func=cmd_run)
    p = command("emulate", "the rig file's emulated drives, backed by the mission's plant, on "
                           "a CAN bridge at 127.0.0.1 (ros2_control: stand-ins for its "
                           "controllers on ROS_DOMAIN_ID) (JSON lines out; faults in: fault "
                           "AXIS [CODE], freeze ENCODER, silence, bus KIND)",
                epilog="exit codes: 0 ended by SIGINT or end of input, 2 a configuration error")
    _mission_args(p, json=False)
    p.add_argument("--rig", required=True, metavar="FILE", help="rig file (config/drives/)")
    p.add_argument("--realtime-priority", type=float, default=REALTIME_PRIORITY.default,
                   metavar="0-99",
                   help="SCHED_FIFO priority of the emulator's threads; 0: the default "
                        "scheduler")
    p.set_defaults(func=cmd_emulate)
    p = command("report", "figures and summary of a recorded run (a run directory or a bag)")
    p.add_argument("run", metavar="RUN_OR_BAG", nargs="?",
                   help="a run directory or a bag (default: the newest run in --runs-dir)")
    p.add_argument("--runs-dir", default="runs", metavar="DIR",
                   help="where sling run made its run directories")
    p.add_argument("--out", metavar="DIR", help="where to write (default: RUN/report)")
    p.add_argument("--compare", action="store_true",
                   help="the offline prediction beside the run, a residual panel per "
                        "quantity, and the differences (absolute and relative)")
    p.add_argument("--layout", choices=LAYOUTS, default="full",
                   help="full: every quantity, commanded beside measured; paper: the "
                        "paper's four panels (angle, length, hub rate, and tension or, with "
                        "limited power, kinetic energy)")
    p.add_argument("--formats", default="png,svg,pdf", metavar="LIST",
                   help="the figures' file types, comma-separated")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_report)
    p = command("replay", "feed a recorded run's states to the controller and compare its "
                          "commands with the recorded ones, sample by sample",
                epilog="exit codes: 0 every command within the tolerance, 1 beyond it (or a "
                       "state answered then is refused now, or nothing to compare), 2 bad "
                       "input (named on stderr)")
    p.add_argument("run", metavar="RUN_OR_BAG", help="a run directory or a bag")
    p.add_argument("--config", metavar="FILE",
                   help="the mission to replay with (default: the one in the bag)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="with --config: override one mission key (repeatable)")
    p.add_argument("--tolerance", type=float, default=1e-9, metavar="X",
                   help="a difference counts beyond X times the channel's peak |command|")
    p.add_argument("--ros", action="store_true",
                   help="through the controller node itself, in its own process on a ROS "
                        "domain of its own, each state waiting for its command (default: its "
                        "loop in this process)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_replay)
    p = command("params", "print the ROS params file of a mission (YAML, for ros2 run and "
                          "launch)")
    _mission_args(p, json=False)  # YAML only: JSON has no infinity, the unlimited limits
    p.add_argument("--mode", choices=RUN_MODES, default=LOCKSTEP,
                   help="the run mode the nodes' parameters are for")
    p.set_defaults(func=cmd_params)
    p = command("param", "set the supervisor's limits while a mission runs (each change is an "
                         f"event in its summary): {', '.join(runtime_params())}",
                epilog="exit codes: 0 set, 2 refused (why on stderr) or no supervisor on the "
                       "domain")
    p.add_argument("assignments", nargs="+", metavar="KEY=VALUE", help="the value is YAML")
    p.add_argument("--domain", type=int, required=True, metavar="ID",
                   help="the run's ROS_DOMAIN_ID (give sling run --domain ID to know it)")
    p.add_argument("--timeout", type=float, default=10.0, metavar="SECONDS",
                   help="how long to wait for the supervisor and its answer")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_param)
    return parser


def json_only_stdout() -> None:
    """--json: stdout carries the one JSON object and nothing else. The middleware
    writes to the process's file descriptor 1 (Fast DDS logs there, from its own
    thread, when a profiles file cannot be read or a shared-memory port is locked),
    and so would a child that inherits it: for the rest of this process descriptor 1
    is stderr, and sys.stdout writes to the real stdout alone."""
    sys.stdout.flush()
    real = os.dup(1)
    os.dup2(2, 1)
    sys.stdout = open(real, "w", buffering=1, encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "json", False):
        json_only_stdout()
    try:
        return args.func(args)
    except SlingError as exc:
        if getattr(args, "json", False):  # --json: one JSON object on every path
            print_json({"error": str(exc)})
        print(f"sling {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
