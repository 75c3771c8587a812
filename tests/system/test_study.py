"""`sling study` as a user runs it: the same seed gives the same table on one worker,
on two and on a Dask cluster (a LocalCluster on 127.0.0.1); a study cut short by
Ctrl-C or SIGTERM keeps the runs it finished and leaves no worker behind; bad input
is named."""
import csv
import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from sling_ros.core.study import INVALID
from tests.conftest import CONFIG
from tests.unit.test_cli import SLING, sling

STUDY = ("study", "--config", str(CONFIG / "paper_fig2.yaml"),
         "--vary", "payload_mass=normal:1000,700",  # some draws negative: invalid runs
         "--vary", "deploy_law=list:measured,damped", "--runs", "4", "--seed", "3")  # seed 3: 2 invalid


def table(out: Path) -> list[dict]:
    with (out / "results.csv").open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def dask_scheduler():
    from distributed import LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0") as cluster:
        yield cluster.scheduler_address


def test_the_same_seed_gives_the_same_table_on_any_workers(tmp_path, dask_scheduler):
    outs = {}
    for name, args in (("one", ("--workers", "1")), ("two", ("--workers", "2")),
                       ("dask", ("--dask", dask_scheduler))):
        outs[name] = tmp_path / name
        done = sling(*STUDY, *args, "--out", str(outs[name]), "--json", check=False)
        assert done.returncode == 1, done.stderr  # the invalid draws fail
        summary = json.loads(done.stdout)
        assert summary["stopped"] is None and summary["planned_runs"] == summary["runs"] == 8
    csvs = {name: (out / "results.csv").read_bytes() for name, out in outs.items()}
    assert csvs["one"] == csvs["two"] == csvs["dask"]
    out = outs["dask"]
    rows = table(out)
    assert [int(r["run"]) for r in rows] == list(range(8))
    assert [r["deploy_law"] for r in rows] == ["measured"] * 4 + ["damped"] * 4
    invalid = [r for r in rows if float(r["payload_mass"]) <= 0]
    assert invalid and all(r["failure"] == INVALID and "payload_mass" in r["reason"]
                           and r["peak_tension_N"] == "" for r in invalid)
    assert all(r["completed"] == "True" for r in rows if r not in invalid)
    parquet = pq.read_table(out / "results.parquet").to_pylist()
    assert [p["run"] for p in parquet] == list(range(8))
    for p, r in zip(parquet, rows):
        assert p["payload_mass"] == float(r["payload_mass"]) and p["failure"] == (r["failure"] or None)
        assert p["peak_tension_N"] == (float(r["peak_tension_N"]) if r["peak_tension_N"] else None)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failures"][INVALID]["runs"] == len(invalid)
    assert summary["completed"] == 8 - len(invalid)
    assert summary["executor"].startswith(f"Dask at {dask_scheduler}")
    assert (out / "study.png").stat().st_size > 10_000 and (out / "study.svg").exists()
    assert not (out / "runs.jsonl").exists()  # the table holds every run


def children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(c) for c in path.read_text().split()] if path.exists() else []


@pytest.mark.parametrize("how", ["Ctrl-C", "SIGTERM"])
def test_a_study_cut_short_keeps_its_finished_runs_and_ends_its_workers(tmp_path, how):
    out = tmp_path / "study"
    proc = subprocess.Popen([SLING, "study", "--config", str(CONFIG / "paper_fig5.yaml"),
                             "--vary", "payload_mass=uniform:900,1100", "--runs", "40",
                             "--workers", "2", "--out", str(out), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # its own group: Ctrl-C reaches them all
    try:
        journal, deadline = out / "runs.jsonl", time.monotonic() + 120
        while not (journal.exists() and len(journal.read_text().splitlines()) >= 2):
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr
            time.sleep(0.2)
        workers = children(proc.pid)
        assert len(workers) == 2
        finished = len(journal.read_text().splitlines())
        if how == "Ctrl-C":
            os.killpg(proc.pid, signal.SIGINT)  # the terminal signals the whole group
        else:
            proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
    assert proc.returncode == 1, stderr
    summary = json.loads(stdout)
    assert summary["stopped"] == how and f"stopped ({how})" in stderr
    rows = table(out)
    assert finished <= len(rows) == summary["runs"] < 40 and summary["planned_runs"] == 40
    assert all(r["completed"] == "True" for r in rows)
    assert sorted(int(r["run"]) for r in rows) == [int(r["run"]) for r in rows]
    deadline = time.monotonic() + 10
    while any(Path(f"/proc/{w}").exists() for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [w for w in workers if Path(f"/proc/{w}").exists()], "a worker outlived its study"


@pytest.mark.parametrize("args, names", [
    (("--vary", "payload_mas=uniform:1,2", "--runs", "2"), "unknown key 'payload_mas'"),
    (("--vary", "payload_mass=uniform:800,1200"), "--runs N: needed"),
    (("--runs", "3"), "--vary KEY=DIST: give at least one"),
    (("--vary", "payload_mass=list:900", "--set", "beta=2"), "paper_fig2.yaml: beta = 2"),
    (("--vary", "payload_mass=list:900", "--dask", "tcp://127.0.0.1:9"), "--dask tcp://127.0.0.1:9"),
])
def test_bad_input_is_named_before_any_run(tmp_path, args, names):
    done = sling("study", "--config", str(CONFIG / "paper_fig2.yaml"), *args, "--out",
                 str(tmp_path / "s"), check=False)
    assert done.returncode == 2 and names in done.stderr, done.stderr
    assert not (tmp_path / "s" / "results.csv").exists()
