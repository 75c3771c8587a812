"""`sling optimize`: the minimum-time schedule, planned and checked in the closed loop,
against the paper's schedules and against what no schedule can beat."""
import json
import re
import signal
import subprocess
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

from sling_ros.core.config import load_mission, read_yaml_file
from sling_ros.core.errors import ConfigError
from sling_ros.core.optimize import energy_bound, libration_period, optimize
from sling_ros.core.simulate import simulate
from tests.conftest import CONFIG
from tests.unit.test_cli import SLING


def test_at_5_kw_the_fastest_schedule_beats_every_scenario_and_fig6():
    """Fig. 6's configuration: the fastest schedule is at least as fast as each of
    scenarios A-D at its best, faster than Fig. 6's own schedule, and no faster than
    the final kinetic energy over the power allows; its run agrees with its plan."""
    base = read_yaml_file(CONFIG / "paper_fig6.yaml", "mission file")
    with ProcessPoolExecutor(2) as pool:
        search = optimize(base, executor=pool)
    fastest = search.fastest
    assert fastest.passed and fastest.run["completed"]
    t = fastest.run["mission_time_s"]
    scenarios = {p.changes["scenario"] for p in search.best.values() if p}
    assert scenarios == {"A", "B", "C", "D"}  # every scenario has a schedule that passed
    assert all(t <= p.run["mission_time_s"] for p in search.best.values() if p)
    assert search.given.passed and t < search.given.run["mission_time_s"]
    assert energy_bound(base) < t
    assert t == pytest.approx(fastest.planned_s, rel=0.01)
    # every schedule that passed was checked in the closed loop, and those that failed say why
    assert all(p.why is None for p in search.checked if p.passed)
    assert all(p.why for p in search.checked if not p.passed)


def test_under_55_kn_the_fastest_fig4_schedule_keeps_the_limit_in_its_own_run(tmp_path):
    """Fig. 4's configuration under a 55 kN limit: Fig. 4 as printed (56.6 kN) fails
    the check; the written schedule, simulated again from its file with one libration
    period after it, completes within the limit, and no faster than unlimited power's
    time-optimal Fig. 2 deployment (1600 s)."""
    out = tmp_path / "fig4-55kN.yaml"
    done = subprocess.run([SLING, "optimize", "--config", str(CONFIG / "paper_fig4.yaml"),
                           "--tension-limit", "55000", "--out", str(out), "--workers", "2",
                           "--json"], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert not result["given"]["passed"] and "> the limit 55000 N" in result["given"]["why"]
    assert result["file"] == str(out)
    best = load_mission(out)
    run = simulate(best, extend=libration_period(read_yaml_file(out, "mission file")))
    assert run.summary["completed"] and run.summary["peak_tension_N"] <= 55000.0
    assert run.summary["mission_time_s"] == result["fastest"]["mission_time_s"]
    assert 1600.0 < run.summary["mission_time_s"] < result["given"]["mission_time_s"]
    for family in result["families"].values():
        if family:
            assert family["peak_tension_N"] <= 55000.0
            assert result["fastest"]["mission_time_s"] <= family["mission_time_s"]


@pytest.mark.parametrize("limit", [51250.0, -1.0, float("inf")])
def test_a_tension_limit_no_schedule_can_keep_is_refused_before_any_run(limit):
    base = read_yaml_file(CONFIG / "paper_fig4.yaml", "mission file")
    with pytest.raises(ConfigError, match=r"nominal tension .* = 51250 N"):
        optimize(base, limit, checked=lambda p: pytest.fail("a run was made"))


def test_ctrl_c_stops_the_search_and_its_workers_writing_nothing(tmp_path):
    out = tmp_path / "stopped.yaml"
    proc = subprocess.Popen([SLING, "optimize", "--config", str(CONFIG / "paper_fig6.yaml"),
                             "--out", str(out), "--workers", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(8.0)  # the search under way (the mission as given, A, B: ~5 s)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert re.search(r"stopped by Ctrl-C after [1-9]\d* closed-loop runs; nothing written", err)
    assert "Traceback" not in err and not out.exists()
    assert not [p for p in Path("/proc").glob("[0-9]*/cmdline") if str(out).encode() in
                _read(p)], "a worker outlived the search"


def _read(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError:  # the process ended meanwhile
        return b""


def test_a_rig_s_declared_delay_is_refused_before_any_run():
    base = {**read_yaml_file(CONFIG / "paper_fig4.yaml", "mission file"), "command_delay": 2}
    with pytest.raises(ConfigError, match="command_delay = 2: the simulator applies"):
        optimize(base, checked=lambda p: pytest.fail("a run was made"))
