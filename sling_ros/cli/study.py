"""`sling study`: runs a study (sling_ros.core.study) on a process pool or a Dask
cluster, with a progress bar, and writes its table (CSV, Parquet), summary (JSON)
and figure. Each finished run is appended to a journal at once, so a study cut
short (Ctrl-C, SIGTERM, a lost worker, a crash) keeps every run it finished."""
from __future__ import annotations

import csv
import json
import math
import os
import signal
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path

from ..core.config import mission_from_dict, parse_override, read_yaml_file
from ..core.errors import ConfigError, SlingError
from ..core.study import (METRICS, PLANT_FIELDS, columns, draw, execute, key_kind,
                          parse_vary, summarize_study)
from ..core.summary import jsonable
from .text import fmt_si, fmt_time

JOURNAL, TABLE, SUMMARY, FIGURE = "runs.jsonl", "results", "summary.json", "study"
DASK_TIMEOUT = 10.0  # s to reach the scheduler


class Interrupted(Exception):
    """SIGTERM: end the study as Ctrl-C does, keeping what it finished."""


def _ignore_interrupts() -> None:  # in each worker: Ctrl-C is the study's to handle
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _terminate(signum, frame):
    raise Interrupted("SIGTERM")


@contextmanager
def executor_for(workers: int, dask: str | None):
    """A process pool of `workers`, or the executor of the Dask scheduler at `dask`
    (its workers need sling_ros installed; the cluster is left running)."""
    if dask is None:
        pool = ProcessPoolExecutor(workers, initializer=_ignore_interrupts)
        try:
            yield pool, f"{workers} worker process{'es' if workers > 1 else ''}"
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        return
    from distributed import Client
    try:
        client = Client(dask, timeout=DASK_TIMEOUT, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise SlingError(f"--dask {dask}: no Dask scheduler answered within "
                         f"{DASK_TIMEOUT:g} s ({type(exc).__name__}: {exc})") from None
    try:
        executor = client.get_executor(pure=False)
        yield executor, f"Dask at {dask}, {len(client.scheduler_info()['workers'])} workers"
    finally:
        executor.shutdown(wait=False)
        client.close()


def base_mission(args) -> dict:
    """The mission file's keys with --set applied, validated as a mission."""
    base = {**read_yaml_file(args.config, "mission file"),
            **dict(parse_override(s) for s in args.set)}
    try:
        mission_from_dict(base)
    except ConfigError as exc:
        raise ConfigError(f"{args.config}: {exc}") from None
    return base


def cmd_study(args) -> int:
    from .main import output_dir  # (main imports this module)
    base = base_mission(args)
    varies = [parse_vary(v) for v in args.vary]
    if not varies:
        raise ConfigError("--vary KEY=DIST: give at least one key to vary")
    if args.runs is None and not all(v.sweep for v in varies):
        raise ConfigError("--runs N: needed when a key is drawn at random (uniform, normal)")
    if args.workers < 1:
        raise ConfigError(f"--workers {args.workers}: must be at least 1")
    if args.extend < 0 or not math.isfinite(args.extend):
        raise ConfigError(f"--extend {args.extend}: must be a finite number of seconds >= 0")
    runs = draw(varies, args.runs or 1, args.seed)
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    scenario = mission_from_dict(base).scenario
    out = output_dir(args.out or f"studies/{stamp}-{scenario}", "--out")
    journal = out / JOURNAL
    rows, stopped = {}, None
    previous = signal.signal(signal.SIGTERM, _terminate)
    t0 = time.monotonic()
    try:
        with executor_for(args.workers, args.dask) as (executor, where):
            out.mkdir(parents=True, exist_ok=True)
            log, bar = journal.open("w", encoding="utf-8"), progress(len(runs))
            try:
                for i, row in execute(base, runs, executor, args.extend):
                    rows[i] = row
                    log.write(json.dumps(jsonable(row)) + "\n")
                    log.flush()
                    bar.update(1)
                    bar.set_postfix(failed=sum(not r["completed"] for r in rows.values()))
            except (KeyboardInterrupt, Interrupted) as exc:
                stopped = "Ctrl-C" if isinstance(exc, KeyboardInterrupt) else str(exc)
            except Exception as exc:  # noqa: BLE001  a lost worker, a broken pool
                stopped = f"{type(exc).__name__}: {exc}"
            finally:
                log.close()
                bar.close()
    finally:
        signal.signal(signal.SIGTERM, previous)
    table = [rows[i] for i in sorted(rows)]
    summary = summarize_study(table, varies, args.seed, len(runs))
    summary.update(config=str(args.config), set=list(args.set), extend_s=args.extend,
                   executor=where, wall_s=round(time.monotonic() - t0, 3), stopped=stopped)
    files = write_outputs(out, table, columns(varies), summary, varies)
    journal.unlink()  # the table holds it all now
    summary["files"] = [str(f) for f in files]
    if args.json:
        print(json.dumps(jsonable(summary), indent=2))
    else:
        print(study_text(summary, scenario))
    if stopped:
        print(f"sling study: stopped ({stopped}) after {len(table)} of {len(runs)} runs; "
              f"those are written", file=sys.stderr)
    return 0 if summary["completed"] == len(runs) else 1


def progress(total: int):
    from tqdm import tqdm  # a bar on a terminal (stderr), silent otherwise
    return tqdm(total=total, unit="run", file=sys.stderr, disable=None, dynamic_ncols=True)


def write_outputs(out: Path, table: list[dict], names: list[str], summary: dict,
                  varies) -> list[Path]:
    """results.csv and results.parquet (a failed run's missing numbers empty / null),
    summary.json and the figure."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    clean = [{k: jsonable(r.get(k)) for k in names} for r in table]
    files = [out / f"{TABLE}.csv", out / f"{TABLE}.parquet", out / SUMMARY]
    with files[0].open("w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, names)
        writer.writeheader()
        writer.writerows({k: "" if v is None else v for k, v in r.items()} for r in clean)
    kinds = {float: pa.float64(), int: pa.int64(), str: pa.string()}
    schema = pa.schema([("run", pa.int64()),
                        *((v.key, kinds[key_kind(v.key)]) for v in varies),
                        ("completed", pa.bool_()), ("failure", pa.string()),
                        ("reason", pa.string()), *((m, pa.float64()) for m in METRICS)])
    pq.write_table(pa.Table.from_pylist(clean, schema=schema), files[1])
    files[2].write_text(json.dumps(jsonable(summary), indent=2) + "\n", encoding="utf-8")
    if table:
        from .figures import plot_study
        files += plot_study(table, varies, [out / f"{FIGURE}.png", out / f"{FIGURE}.svg"],
                            f"{summary['completed']} of {summary['runs']} runs complete "
                            f"(seed {summary['seed']})")
    return files


UNITS = {"_rad_s": "rad/s", "_N": "N", "_J": "J", "_m": "m"}  # by the key's suffix


def study_text(s: dict, scenario: str) -> str:
    lines = [f"Study: scenario {scenario}, {s['runs']} of {s['planned_runs']} runs "
             f"(seed {s['seed']}) on {s['executor']}, {s['wall_s']:.1f} s",
             f"  vary              {'; '.join(s['vary'])}",
             f"  completed         {s['completed']} of {s['runs']}",
             f"  {'':<24}{'p5':>16}{'p50':>16}{'p95':>16}{'max':>16}"]
    for key, q in s["metrics"].items():
        if q is None:
            continue
        unit = next((u for suffix, u in UNITS.items() if key.endswith(suffix)), None)
        cell = ((lambda x: fmt_si(x, unit)) if unit else
                (lambda x: fmt_time(x).split(" (")[0]) if key.endswith("_s") else
                (lambda x: f"{x:.6g}"))
        lines.append(f"  {key:<24}" + "".join(f"{cell(q[p]):>16}"
                                              for p in ("p5", "p50", "p95", "max")))
    for kind, f in s["failures"].items():
        lines.append(f"  failed: {kind:<9}{f['runs']} runs; run {f['first_run']}: {f['example']}")
    lines += [f"  wrote             {path}" for path in s["files"]]
    return "\n".join(lines)


def add_study_command(command) -> None:
    """The `sling study` subcommand (`command`: main's subparser maker)."""
    from .main import _mission_args
    p = command("study", "a Monte Carlo or sweep of offline runs over mission keys: a "
                         "results table (CSV, Parquet), a summary and figures",
                epilog="exit codes: 0 every run completed, 1 a run failed (the failures and "
                       "their reasons are in the summary) or the study was stopped, 2 a "
                       "configuration error")
    _mission_args(p)
    p.add_argument("--vary", action="append", default=[], metavar="KEY=DIST",
                   help="a mission key, or a plant key the controller does not know "
                        f"({', '.join(PLANT_FIELDS)}), and its distribution: "
                        "uniform:LOW,HIGH, normal:MEAN,SD, or list:A,B,C (a sweep; lists "
                        "combine as a grid) (repeatable)")
    p.add_argument("--runs", type=int, default=None, metavar="N",
                   help="runs (per grid point when a key is a list; default 1 when every key "
                        "is a list)")
    p.add_argument("--seed", type=int, default=0, help="the random draws' seed")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, metavar="W",
                   help="worker processes")
    p.add_argument("--dask", metavar="ADDRESS",
                   help="run on this Dask scheduler (tcp://HOST:PORT) instead of local "
                        "processes; its workers need sling_ros installed")
    p.add_argument("--extend", type=float, default=0.0, metavar="SECONDS",
                   help="run each mission on after it completes, holding its final state")
    p.add_argument("--out", metavar="DIR",
                   help="where to write (default: studies/<UTC time>-<scenario>/)")
    p.set_defaults(func=cmd_study)
