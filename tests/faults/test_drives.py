"""Faults of a rig through `sling run --mode hil`, injected into the emulated drives
from outside (`sling emulate`, started by the test, faults on its standard input)
or done to a node (a signal); judged from the emulator's log of its own plant."""
from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import time
from pathlib import Path

from types import SimpleNamespace

import pytest
import yaml

from sling_ros.core.dynamics import PlantParams, SlingState, kinetic_energy
from sling_ros.drives.rig import AXES
from sling_ros.nodes import CONTROLLER, DRIVE
from tests.conftest import CONFIG, mission
from tests.processes import (SLING, assert_held, child, end, explicit_domain, rerun_if_starved,
                             sling_command)
from tests.system.test_hil import (CAN_BACKENDS, DISABLED, LEFT_ALONE, emulator_states,
                                   rig_file, run_states, wait_for_deployment)

LAB = CONFIG / "lab_ideal.yaml"


class Emulator:
    """`sling emulate` on the rig's remote bus; its JSON lines kept as they come."""

    def __init__(self, rig: Path, log: Path):
        self.log = log
        self.proc = subprocess.Popen([SLING, "emulate", "--config", str(LAB), "--rig", str(rig)],
                                     stdin=subprocess.PIPE, stdout=open(log, "w"),
                                     stderr=subprocess.STDOUT, text=True)
        deadline = time.monotonic() + 30
        while '"ready"' not in log.read_text():
            assert self.proc.poll() is None and time.monotonic() < deadline, log.read_text()
            time.sleep(0.05)

    def inject(self, fault: str) -> float:
        self.proc.stdin.write(fault + "\n")
        self.proc.stdin.flush()
        return time.monotonic()

    def states(self) -> list[dict]:
        """The states the emulator has logged (not a line it is still writing)."""
        lines = self.log.read_text().split("\n")[:-1]
        return [json.loads(line)["state"] for line in lines if line.startswith('{"state"')]


@pytest.fixture
def real_bus_rig(tmp_path, backend):
    """The emulated rig as `sling run` sees a real one (emulated: false): the test
    runs the emulator."""
    path = rig_file(tmp_path, backend)
    data = yaml.safe_load(path.read_text())
    data["emulated"] = False
    path.write_text(yaml.safe_dump(data))
    emulator = Emulator(path, tmp_path / "emulator.log")
    try:
        yield path, emulator
    finally:
        end(emulator.proc)


def plant_state(s: dict) -> SlingState:
    """The sling's state in one of the emulator's logged states."""
    return SlingState(*(s[f] for f in SlingState._fields))


def run_hil(rig: Path, tmp_path: Path, *args: str) -> subprocess.Popen:
    return subprocess.Popen(
        sling_command("lab_ideal", "--mode", "hil", "--rig", str(rig), "--domain",
                      str(explicit_domain()), "--runs-dir", str(tmp_path / "runs"),
                      "--timeout", "120", *args),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@rerun_if_starved
@pytest.mark.parametrize("backend, fault, reason", [
    ("cia402", "fault hub 0x2310", "drives: hub drive in FAULT, EMCY 0x2310"),  # measured on: tripped
    ("cia402", "freeze winch", "drives: winch encoder frozen"),  # no state to trust: the plant lost
    ("odrive", "fault hub 0x20", "drives: hub drive in IDLE, axis error 0x00000020 DRV_FAULT"),
    ("odrive", "bus off", "drives: CAN bus off: the host's CAN controller sends nothing"),
])
def test_a_drive_fault_trips_and_the_drives_stop_the_sling(real_bus_rig, tmp_path, fault, reason):
    rig, emulator = real_bus_rig
    run = run_hil(rig, tmp_path)
    try:
        wait_for_deployment(emulator.states, run)
        injected = emulator.inject(fault)
        out, err = run.communicate(timeout=120)
    finally:
        end(run)
    result = json.loads(out)
    assert run.returncode in (1, 5) and result["outcome"] in ("tripped", "failed"), err
    trips = [e["event"] for e in result["events"] if e["event"].startswith("trip")]
    assert any(t.startswith(f"trip: {reason}") for t in trips), trips
    after = [s for s in emulator.states() if s["wall"] > injected + 0.5]
    assert after and all(s["length_rate"] == 0.0 for s in after)  # the winch held
    assert after[-1]["length"] < 1.0  # stopped mid-deployment, not paid out
    # each drive's quick stop (ODrive: the driver's, in closed loop), then disabled
    assert after[-1]["winch_state"] in ("QUICK STOP ACTIVE", "SWITCH ON DISABLED",
                                        "CLOSED_LOOP_CONTROL", "IDLE")


@rerun_if_starved
@pytest.mark.parametrize("backend", CAN_BACKENDS)  # ros2_control's controllers hold the last
def test_bus_silence_loses_the_plant_and_the_drives_stop_by_themselves(real_bus_rig, tmp_path,
                                                                        backend):
    rig, emulator = real_bus_rig
    run = run_hil(rig, tmp_path)
    try:
        wait_for_deployment(emulator.states, run)
        injected = emulator.inject("silence")
        out, err = run.communicate(timeout=120)
    finally:
        end(run)
    result = json.loads(out)
    assert run.returncode in (1, 5) and result["outcome"] in ("tripped", "failed"), err
    after = [s for s in emulator.states() if s["wall"] > injected + 1.0]
    # the drives' own stop: CiA-402's quick stop, an ODrive's watchdog and brake
    assert after and all(s["length_rate"] == 0.0 for s in after)
    assert after[-1].get("free_steps", 1) > 0  # CiA-402: the physics went on without SYNC
    assert after[-1].get("winch_braked", True)


@rerun_if_starved
@pytest.mark.parametrize("backend", CAN_BACKENDS)  # ros2_control: its mission rarely gets there
def test_a_silent_controller_is_held_by_the_drive_node_within_its_timeout(tmp_path, backend):
    run = subprocess.Popen(
        sling_command("lab_ideal", "--mode", "hil", "--rig", str(rig_file(tmp_path, backend)),
                      "--domain", str(explicit_domain()), "--runs-dir", str(tmp_path / "runs"),
                      "--timeout", "120", "--command-timeout", "0.05"),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    controller = None
    try:
        controller = child(run, CONTROLLER.executable)
        # into the deployment (on a loaded CI host the start once took longer than a fixed
        # 8 s: the controller was stopped before the mission began, and nothing moved)
        wait_for_deployment(run_states(tmp_path / "runs"), run)
        stopped = time.monotonic()
        os.kill(controller, signal.SIGSTOP)
        out, err = run.communicate(timeout=120)
    finally:
        end(run)
        if controller is not None:  # this test stopped it: a run that ended early left it so
            with contextlib.suppress(ProcessLookupError):
                os.kill(controller, signal.SIGKILL)
    result = json.loads(out)
    states = [s for s in emulator_states(Path(result["run_dir"])) if s["wall"] > stopped]
    held = next(i for i, s in enumerate(states) if s["length_rate"] == 0.0)
    # the first state logged with the winch stopped: within the timeout (0.05 s), a
    # cycle, and the log's report period (0.1 s), with 0.15 s for a loaded machine
    assert states[held]["wall"] - stopped < 0.05 + 0.01 + 0.1 + 0.15, states[:held + 1]
    held = states[held:]
    assert held[0]["length"] < 1.0
    assert_held([SimpleNamespace(state=plant_state(s)) for s in held[:20]],
                rate=held[0]["theta_dot"], rel=0.01, least=10)


@rerun_if_starved
@pytest.mark.parametrize("backend", CAN_BACKENDS)
def test_a_drive_node_stopped_past_the_drives_own_stop_ends_without_moving_them(
        real_bus_rig, tmp_path, backend):
    """The drive node stopped (SIGSTOP) mid-deployment until the drives have stopped by
    themselves (CiA-402's heartbeat quick stop, an ODrive's watchdog), then Ctrl-C to
    `sling run`: continued, the drive node ends on its own path, and leaves the drives
    as they stopped: the winch still, no drive enabled again, and once the hub's drive
    is passive (CiA-402's quick-stop ramp may drive it against the tether's pull), no
    energy put in (an idle hub coasts, trading speed with the librating tether)."""
    rig, emulator = real_bus_rig
    run = run_hil(rig, tmp_path)
    drive = None
    try:
        drive = child(run, DRIVE.executable)
        wait_for_deployment(emulator.states, run)
        os.kill(drive, signal.SIGSTOP)
        deadline = time.monotonic() + 10.0
        while not all(emulator.states()[-1][f"{d}_state"] in LEFT_ALONE[backend] for d in AXES):
            assert time.monotonic() < deadline, emulator.states()[-1]
            time.sleep(0.05)
        left = emulator.states()[-1]
        if run.poll() is None:  # (or the mission failed by itself, the plant unheard)
            run.send_signal(signal.SIGINT)
        out, err = run.communicate(timeout=120)
    finally:
        end(run)
        if drive is not None:  # this test stopped it: a run that did not continue it
            with contextlib.suppress(ProcessLookupError):
                os.kill(drive, signal.SIGKILL)
    result = json.loads(out)
    # (aborted by the Ctrl-C; failed, the plant unheard; or tripped on its own before it)
    assert result["outcome"] in ("aborted", "failed", "tripped"), err
    assert result["node_exit_codes"][DRIVE.executable] == 0, result.get("node_logs")
    assert "killed_after_grace" not in result
    time.sleep(1.0)  # the emulated drives, left to themselves
    after = [s for s in emulator.states() if s["wall"] > left["wall"]]
    assert after and all(s["length_rate"] == 0.0 for s in after)
    assert all(s[f"{d}_state"] in LEFT_ALONE[backend] + DISABLED[backend]
               for s in after for d in AXES), after[-1]
    params = PlantParams.from_mission(mission("lab_ideal"))

    def energy(s):
        return kinetic_energy(params, plant_state(s))
    passive = [s for s in after if s["hub_state"] in DISABLED[backend]]
    assert passive and max(map(energy, passive)) <= energy(passive[0]) * (1 + 1e-3)
