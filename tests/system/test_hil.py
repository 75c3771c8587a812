"""`sling run --mode hil` through the whole stack, for each backend:
sling_drive_node talking CANopen to emulated CiA-402 drives, or CANSimple to
emulated ODrive axes, of `sling emulate` over python-can-remote on 127.0.0.1, or
ROS to its stand-ins for ros2_control's controllers, backed by the core's plant. What the rig does afterwards is read from the
emulator's own log of its plant."""
from __future__ import annotations

import json
import os
import socket
import subprocess
import time
from pathlib import Path
from typing import Callable

import pytest
import yaml

from sling_ros.nodes import CONTROLLER, DRIVE, RECORDER, REALTIME_PRIORITY, SUPERVISOR
from tests.conftest import CONFIG, closed_loop
from tests.processes import (assert_clean_exits, child, end, ended_early, explicit_domain,
                             rerun_if_starved, scheduling, sling_command, starved)

RIGS = {"cia402": CONFIG / "drives" / "cia402_emulated.yaml",
        "odrive": CONFIG / "drives" / "odrive_emulated.yaml",
        "ros2_control": CONFIG / "drives" / "ros2_control_emulated.yaml"}
BACKENDS = list(RIGS)
CAN_BACKENDS = ["cia402", "odrive"]
# the drives' states once disabled (ros2_control's stand-ins report their loop)
DISABLED = {"cia402": ("READY TO SWITCH ON", "SWITCH ON DISABLED"), "odrive": ("IDLE",),
            "ros2_control": ("active",)}
# what the drives do by themselves once the driver is gone: CiA-402 drives' heartbeat
# consumer quick-stops them (the winch holds); an ODrive's watchdog idles them (the
# winch braked, the hub coasting); ros2_control's controllers hold the last command,
# so a rig on them is stopped by the drive node on a signal, and not by itself
LEFT_ALONE = {"cia402": ("QUICK STOP ACTIVE",), "odrive": ("IDLE",), "ros2_control": ("active",)}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rig_file(tmp_path: Path, backend: str = "cia402", **sections: dict) -> Path:
    """The shipped rig on a port of the test's own (beside its EDS), these sections'
    keys changed."""
    rig = RIGS[backend]
    data = yaml.safe_load(rig.read_text())
    for section, keys in sections.items():
        data[section].update(keys)
    if data.get("bus", {}).get("interface") == "remote":
        data["bus"]["channel"] = f"ws://127.0.0.1:{free_port()}/"
    if "eds" in data:
        data["eds"] = str((rig.parent / data["eds"]).resolve())
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def emulator_states(run_dir: Path) -> list[dict]:
    """The emulated plant's logged states, of complete lines only (it may be writing)."""
    lines = (run_dir / "sling_emulator.log").read_text().split("\n")[:-1]
    return [json.loads(line)["state"] for line in lines if line.startswith('{"state"')]


def run_states(runs: Path) -> Callable[[], list[dict]]:
    """The logged states of the emulator that `sling run` started under `runs`."""
    return lambda: [s for log in runs.glob("*/sling_emulator.log")
                    for s in emulator_states(log.parent)]


def wait_for_deployment(states: Callable[[], list[dict]], run: subprocess.Popen,
                        timeout: float = 60.0) -> None:
    """Until the emulated winch has paid out 0.1 m, where the lab tether pulls tens of mN
    and no longer the 1.8 mN of its start (start-up takes longer on a loaded machine
    than any fixed pause)."""
    deadline = time.monotonic() + timeout
    while run.poll() is None:
        if any(s["length"] > 0.1 for s in states()):
            return
        if time.monotonic() > deadline:
            pytest.fail(f"the winch did not pay out 0.1 m within {timeout:g} s")
        time.sleep(0.1)
    ended_early(run, "the winch paid out 0.1 m")


def hil(tmp_path: Path, backend: str, *args: str, **sections: dict) -> list[str]:
    return sling_command("lab_ideal", "--mode", "hil",
                         "--rig", str(rig_file(tmp_path, backend, **sections)),
                         "--domain", str(explicit_domain()), "--runs-dir", str(tmp_path / "runs"),
                         "--timeout", "120", *args)


OUTCOME_CODES = {"complete": 0, "degraded": 4, "tripped": 1, "failed": 5}


@pytest.mark.parametrize("backend", BACKENDS)
def test_the_lab_mission_through_the_stack_ends_honestly_and_leaves_the_rig_stopped(
        tmp_path, backend):
    out = subprocess.run(hil(tmp_path, backend), capture_output=True, text=True, timeout=240)
    result = json.loads(out.stdout)
    why = (result.get("error"), result.get("violations"), out.stderr[-2000:])
    assert OUTCOME_CODES.get(result.get("outcome")) == out.returncode, why
    # The CAN backends complete unless the host starves the loop: its nodes and the
    # emulator run under SCHED_FIFO (bench/hil_loop.py measures how often, idle and
    # loaded), yet on a shared CI host the loop was once starved (commands 5 ms after
    # their SYNC at p50 against 1.8 ms, 83 cycles short of feedback, 4 watchdog holds),
    # the hub fell 2-3 % short of its final rate and the run was degraded or failed,
    # as it must be; its own timing report then names the starvation. ros2_control's
    # commands come back through four ROS hops: with a core busy and the disk writing
    # flat out, its tracking can cross the envelope's 10 % (a trip, as it must), and
    # once in CI its joint states stopped for 0.34 s before the start (msg_docs/drives.md)
    # A host starved harder still (37 % CPU steal, 8 % of states late, 14 watchdog
    # holds) once let the CiA-402 run's tracking cross the 10 %: a trip, as it must
    timing, drives = result.get("timing", {}), result.get("drives", {})
    honest = ("complete",) + (("degraded", "failed", "tripped") if starved(result) else ()) + (
        () if backend in CAN_BACKENDS else ("tripped",))
    assert result["outcome"] in honest, (why, timing, drives)
    if result["outcome"] in ("degraded", "failed") or (
            result["outcome"] == "tripped" and backend in CAN_BACKENDS):
        assert any(v.startswith("deadline misses ") for v in result["violations"]) \
            or int(drives["watchdog_events"]) > 0, why
    assert_clean_exits(result)
    last = emulator_states(Path(result["run_dir"]))[-1]
    if result["outcome"] == "complete":
        # the supervisor's envelope held throughout: the measured state within 10 % of
        # the offline prediction's peak hub rate, tether angle and final length, no
        # tension trip; how much closer it comes depends on the loop's timing, which
        # bench/hil_loop.py measures
        offline = closed_loop("lab_ideal").summary
        assert result["mission_time_s"] == pytest.approx(offline["mission_time_s"], rel=0.1)
        assert result["final_length_m"] == pytest.approx(1.0, abs=1e-5)
        assert result["drivers_hold"]["why_not"] is None
        assert last["length"] == pytest.approx(1.0, abs=1e-6)
    # the plant's own last states, whatever the outcome: the winch still, both drives
    # disabled by the drive node's stop (CiA-402: READY TO SWITCH ON, or SWITCH ON
    # DISABLED once their heartbeat consumer has seen the driver go; ODrive: IDLE, the
    # winch braked; ros2_control: zero torque, rate 0), never left enabled
    assert last["length_rate"] == 0.0 and last["torque"] == 0.0
    for axis in ("hub", "winch"):
        assert last[f"{axis}_state"] in DISABLED[backend]
    assert last.get("winch_braked", True)


@pytest.mark.parametrize("declared", [False, True])
def test_a_noisy_load_cell_is_taken_for_a_slack_tether_only_where_it_can_tell(
        tmp_path, declared):
    """The rig's load cell with 1 % of the nominal tension as rms noise (0.0198 N)
    against the 1.8 mN the tether pulls as the deployment starts. Undeclared, the
    supervisor takes that noise for a slack tether and trips at the start, and the rig
    holds (or the run fails, naming the drivers' hold, when a tether librating on the
    winch's dead stop drags the hub past 1 %); declared in the rig file (tension.noise,
    which sling run passes on as the supervisor's load_cell_noise), no slack trip, and
    the mission runs to its end."""
    sd = 0.01 * closed_loop("lab_ideal").summary["nominal_tension_N"]
    out = subprocess.run(hil(tmp_path, "cia402", emulation={"load_cell_noise": sd},
                             tension={"noise": sd if declared else 0.0}),
                         capture_output=True, text=True, timeout=240)
    result = json.loads(out.stdout)
    why = (result.get("error"), result.get("violations"), out.stderr[-2000:])
    assert OUTCOME_CODES.get(result.get("outcome")) == out.returncode, why
    slack = [v for v in result["violations"] if v.startswith("slack tether")]
    last = emulator_states(Path(result["run_dir"]))[-1]
    if declared:
        assert not slack, why
        # complete, unless a starved host spoilt the run (as the test above accepts)
        assert result["outcome"] == "complete" or starved(result), why
        if result["outcome"] == "complete":
            assert last["length"] == pytest.approx(1.0, abs=1e-6)
    else:
        assert slack and result["outcome"] in ("tripped", "failed"), why
        if result["outcome"] == "failed":  # the drivers' own hold judged, and named: once the
            # winch stopped dead 2 cm out, the tether librated +-88 deg and dragged the
            # light hub 1.2 % off its held rate (SafeHold: within 1.2 %), past the 1 % check
            assert result["error"].startswith("the motor drivers do not hold the sling"), why
        assert last["length"] < 0.5  # held early in the deployment
    assert_clean_exits(result)
    assert last["length_rate"] == 0.0 and last["torque"] == 0.0
    assert all(last[f"{axis}_state"] in DISABLED["cia402"] for axis in ("hub", "winch"))


@rerun_if_starved
@pytest.mark.parametrize("backend, sig", [  # a dead driver, a frozen one, one stopped
    ("cia402", "KILL"), ("cia402", "STOP"), ("odrive", "KILL"), ("ros2_control", "INT")])
def test_a_lost_drive_node_leaves_the_drives_stopping_by_themselves(tmp_path, backend, sig):
    run = subprocess.Popen(hil(tmp_path, backend), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True)
    try:
        drive = child(run, DRIVE.executable)
        wait_for_deployment(run_states(tmp_path / "runs"), run)
        # the loop's nodes and the emulator under SCHED_FIFO, the recorder not
        fifo = {(os.SCHED_FIFO, REALTIME_PRIORITY.default)}
        for name in (DRIVE.executable, CONTROLLER.executable, SUPERVISOR.executable, "emulate"):
            assert scheduling(child(run, name)) == fifo, name
        assert scheduling(child(run, RECORDER.executable)) == {(os.SCHED_OTHER, 0)}
        subprocess.run(["kill", f"-{sig}", str(drive)], check=True)
        out, err = run.communicate(timeout=120)
    finally:
        end(run)
    result = json.loads(out)
    # a lost node fails the mission; a host that starved the loop can trip it before
    # the kill (once in CI: a drive watchdog hold at 0.6 s, the tether then 0.05 %
    # beyond its angle limit), its report naming the starvation
    assert result["outcome"] == "failed" or (
        result["outcome"] == "tripped" and starved(result)), (result["violations"], err)
    assert run.returncode == OUTCOME_CODES[result["outcome"]], err
    states = emulator_states(Path(result["run_dir"]))
    moving = [s for s in states if s["length_rate"] > 0.01]
    assert moving, "the winch never moved"
    last = states[-1]
    assert last["winch_state"] in LEFT_ALONE[backend] and last["length_rate"] == 0.0
    assert last["length"] < 1.0  # stopped mid-deployment: held, not paid out
    assert last["hub_state"] in (*LEFT_ALONE[backend], "SWITCH ON DISABLED")
    assert last.get("winch_braked", True)
