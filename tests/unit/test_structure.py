"""The shape the stack promises: one compiled kernel that computes exactly what its
Python source says, one End per phase for every consumer, the layering, the node
list as the one source of the node packages, and params files with one mission."""
import importlib
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
import yaml

from sling_ros.core.config import SCHEMA
from sling_ros.core.dynamics import SlingState
from sling_ros.core.phases import End, PhaseSequence, prepare
from sling_ros.core.simulate import state_at
from sling_ros.core.vocabulary import DRIVERS, RUN_MODES
from sling_ros.launcher.processes import graph
from sling_ros.nodes import NODES, PLANT
from tests.conftest import CONFIG, closed_loop, mission

ROOT = CONFIG.parent

SERIES_DUMP = """
import json, sys
from sling_ros.core.config import load_mission
from sling_ros.core.simulate import simulate
run = simulate(load_mission(sys.argv[1]))
print(json.dumps({k: v.tolist() for k, v in run.series.items()}))
"""


@pytest.mark.parametrize("name", ["lab_ideal", "paper_fig4"])
def test_the_compiled_kernel_computes_what_its_python_source_says(name):
    """numba without fastmath keeps IEEE arithmetic operation for operation: the
    compiled run and the same code run as plain Python (NUMBA_DISABLE_JIT=1) agree
    to the last bit, every sample of every series."""
    runs = []
    for disable in ("0", "1"):
        env = dict(os.environ, NUMBA_DISABLE_JIT=disable)
        out = subprocess.run([sys.executable, "-c", SERIES_DUMP, str(CONFIG / f"{name}.yaml")],
                             capture_output=True, text=True, env=env, timeout=300, cwd=ROOT)
        assert out.returncode == 0, out.stderr
        runs.append(json.loads(out.stdout))
    compiled, python = runs
    assert compiled.keys() == python.keys()
    for key in compiled:
        assert np.array_equal(compiled[key], python[key]), key


@pytest.mark.parametrize("name", ["paper_fig4", "paper_fig6", "lab_ideal", "paper_fig5"])
def test_the_tracker_on_measured_states_enters_each_phase_where_the_controller_did(name):
    run = closed_loop(name)
    tracker = PhaseSequence(prepare(run.mission))
    s = run.series
    for k in range(len(s["t"])):
        tracker.update(s["t"][k], state_at(s, k))
    assert tracker.transitions == run.transitions  # the same End, on the same samples


@pytest.mark.parametrize("end,quantity", [
    (End(End.LENGTH, 20000.0), 4), (End(End.RATE, 0.05), 1), (End(End.TIME, 120.0), None)])
def test_an_end_and_its_solve_ivp_event_are_one_condition(end, quantity):
    """reached() turns true where the event function crosses zero upwards (a timed
    end a hair early, so that a sample on the grid is not missed by round-off)."""
    t_start = 1000.0
    event = end.event(t_start)
    assert event.terminal and event.direction == 1
    for x in np.linspace(0.9, 1.1, 2001) * end.value:
        y = np.zeros(5)
        if quantity is None:
            t, tau = t_start + x, x
        else:
            y[quantity], t, tau = x, t_start, 0.0
        state = SlingState(0.0, y[1], 0.0, 0.0, y[4] if quantity == 4 else 1.0, 0.0)
        crossed = event(t, y) >= 0.0
        if quantity is None:
            assert end.reached(tau, state) == (tau >= end.value * (1 - 1e-12))
            assert crossed == (tau >= end.value)
        else:
            assert end.reached(tau, state) == crossed
    assert End(End.NEVER).event(t_start) is None
    assert not End(End.NEVER).reached(math.inf, SlingState(0, 1e9, 0, 0, 1e9, 0))


def test_a_length_end_follows_the_schedule_when_the_phase_has_one():
    end = End(End.LENGTH, 100.0)
    event = end.event(0.0, schedule=lambda tau: 10.0 * tau)
    assert event(5.0, [0, 0, 0, 0, 99.0]) < 0.0 < event(10.0, [0, 0, 0, 0, 99.0])


def test_supervision_and_ros_glue_do_not_import_the_offline_simulator():
    code = ("import sys, sling_ros.core.supervision, sling_ros.core.controller, "
            "sling_ros.ros.convert, sling_ros.launcher.mission;"
            "print('sling_ros.core.simulate' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_the_drive_layer_runs_without_rclpy():
    modules = ", ".join(f"sling_ros.drives.{m}" for m in (
        "rig", "scaling", "drive", "monitor", "cia402", "odrive", "emulator", "cia402_emulator",
        "odrive_emulator", "serve"))
    code = f"import sys, {modules}; print('rclpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_every_node_is_a_package_of_its_executables_name():
    assert len({spec.executable for spec in NODES}) == len(NODES)
    assert len({spec.name for spec in NODES}) == len(NODES)
    for mode in RUN_MODES:  # one plant in each mode, ours unless drivers are the plant
        plants = [spec for spec in graph(mode, record=True) if spec.role == PLANT]
        assert len(plants) == (0 if mode == DRIVERS else 1), mode
    for spec in NODES:
        module, function = spec.entry.split(":")
        assert module == f"{spec.executable}.node"
        assert callable(getattr(importlib.import_module(module), function))


def test_a_params_file_holds_the_mission_once_and_each_nodes_own_parameters():
    out = subprocess.run([str(os.path.join(os.path.dirname(sys.executable), "sling")), "params",
                          "--config", str(CONFIG / "lab_ideal.yaml"), "--mode", "realtime"],
                         capture_output=True, text=True, timeout=120, check=True)
    blocks = {name: block["ros__parameters"] for name, block in yaml.safe_load(out.stdout).items()}
    assert set(blocks["/**"]) == {p.name for p in SCHEMA}
    assert blocks["/**"]["control_period"] == mission("lab_ideal").control_period
    own = {spec.name: {p.name for p in spec.params} for spec in NODES}
    for name, params in blocks.items():
        if name != "/**":
            assert set(params) - {"use_sim_time"} <= own[name], name
    assert blocks["sling_sim"]["mode"] == "realtime"
