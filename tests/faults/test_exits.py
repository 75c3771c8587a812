"""Every exit of `sling run` in drivers mode leaves the plant held, judged from
the plant's own states after `sling run` has gone: Ctrl-C and SIGTERM to it, the
controller or the recorder killed, the drivers frozen, the --timeout. The drivers are a separate
process (the simulator in realtime, whose command watchdog is the contract's);
each test has a ROS domain of its own. The supervisor's silent-controller trip
is widened to 0.5 s: on two loaded cores the controller stalls for 40 ms now and
then, which trips the default (3 periods: tests/faults/test_watchdog.py) and
would change the exit under test."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from sling_ros.nodes import CONTROLLER, RECORDER
from sling_ros.recording.reader import read_run
from sling_ros.ros import convert, names
from tests.conftest import mission
from tests.processes import (Probe, assert_held, child, drivers, end, explicit_domain,
                             sling_command)
from tests.ros.test_nodes import read_bag
from tests.system.test_report import SLING

FINAL = mission("lab_ideal").final_length
DEPLOYING = 0.2  # m: mid-deployment of the lab mission (0.1 -> 1 m)


def start_run(domain: int, *args: str) -> subprocess.Popen:
    return subprocess.Popen(sling_command("lab_ideal", "--mode", "drivers", "--domain",
                                          str(domain), "--command-timeout", "0.5", *args),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(run: subprocess.Popen, timeout: float = 60.0) -> tuple[int, dict]:
    try:
        out, err = run.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        end(run)
        raise
    assert out, err
    try:
        return run.returncode, json.loads(out)
    except ValueError:  # seen once under heavy load: say what sling run printed instead
        raise AssertionError(f"sling run (exit {run.returncode}) printed no JSON: "
                             f"stdout {out[-2000:]!r} stderr {err[-2000:]!r}") from None


def deploying(probe: Probe) -> bool:
    return bool(probe.states) and probe.states[-1][1].state.length > DEPLOYING


def wait_deploying(probe: Probe, run: subprocess.Popen, timeout: float = 60.0) -> None:
    """Until the plant is mid-deployment; if it never gets there, what `sling run` said."""
    try:
        probe.spin_until(lambda: deploying(probe) or run.poll() is not None, timeout,
                         "the deployment")
    finally:
        if not deploying(probe):
            end(run)
            out, err = run.communicate()
            try:
                said = {k: v for k, v in json.loads(out).items()
                        if k in ("error", "violations", "events")}
            except ValueError:
                said = out[-2000:]
            raise AssertionError(f"not deploying ({len(probe.states)} states seen); sling run "
                                 f"exit {run.returncode}: {said} {err[-2000:]}")


def kill_mid_deployment(probe: Probe, run: subprocess.Popen,
                        executable: str) -> tuple[float, float]:
    """SIGKILL `run`'s node `executable` once the plant is mid-deployment; the
    times just before and just after."""
    pid = child(run, executable)
    wait_deploying(probe, run)
    before = time.monotonic()
    subprocess.run(["kill", "-KILL", str(pid)], check=True)
    return before, time.monotonic()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_to_sling_run_aborts_and_leaves_the_drivers_holding(tmp_path, sig):
    domain = explicit_domain()
    with drivers(tmp_path, domain), Probe(domain) as probe:
        run = start_run(domain)
        try:
            wait_deploying(probe, run)
            run.send_signal(sig)
            code, result = finish(run)
        finally:
            end(run)
        assert code == 1 and result["outcome"] == "aborted", (result.get("error"), result.get("violations"), result.get("events"))
        assert result["error"] == "interrupted: the mission was aborted"
        assert result["drivers_hold"]["why_not"] is None
        assert any(e["event"] == "mode abort: operator abort" for e in result["events"])
        gone = time.monotonic()
        probe.spin_for(2.0)
        held = probe.since(gone)
        assert_held(held)
        assert DEPLOYING < held[0].state.length < FINAL  # stopped where it was, mid-deployment
        assert held[0].state.theta_dot == pytest.approx(3.0, rel=0.02)  # the deployment rate


def test_a_killed_controller_fails_the_run_and_the_drivers_hold(tmp_path):
    domain = explicit_domain()
    with drivers(tmp_path, domain), Probe(domain) as probe:
        run = start_run(domain, "--runs-dir", str(tmp_path / "runs"))
        try:
            killed, _ = kill_mid_deployment(probe, run, CONTROLLER.executable)
            code, result = finish(run)
        finally:
            end(run)
        assert code == 5 and result["outcome"] == "failed", (result.get("error"), result.get("violations"), result.get("events"))
        assert CONTROLLER.executable in result["error"]
        assert result["drivers_hold"]["why_not"] is None
        probe.spin_for(1.0)
        assert_held(probe.since(killed + 0.5))  # the drivers' watchdog, 30 ms after the kill
    # the recorder stopped last, after the fault's data: the trip in the bag's summary
    recorded = read_run(Path(result["bag_path"]))  # (tripped, then aborted by sling run)
    assert recorded.summary["outcome"] in ("tripped", "aborted"), recorded.summary["events"]
    assert any(e["event"].startswith("trip: controller silent")
               for e in recorded.summary["events"])
    assert not recorded.recovery.completed  # closed, not left for recovery


def test_a_killed_recorder_fails_the_run_and_its_bag_is_reported_to_its_last_flush(tmp_path):
    """The recorder SIGKILLed mid-deployment: the run fails (nothing more can be
    recorded), the drivers hold; `sling report` completes the file it left and
    reports the run from the states it had flushed, every state the plant sent up
    to a flush period before the kill among them."""
    domain = explicit_domain()
    with drivers(tmp_path, domain), Probe(domain) as probe:
        run = start_run(domain, "--runs-dir", str(tmp_path / "runs"))
        try:
            _, killed = kill_mid_deployment(probe, run, RECORDER.executable)
            code, result = finish(run)
        finally:
            end(run)
        assert code == 5 and result["outcome"] == "failed", (result.get("error"), result.get("events"))
        assert RECORDER.executable in result["error"]
        assert result["drivers_hold"]["why_not"] is None
        probe.spin_for(1.0)
        assert_held(probe.since(killed + 0.5))
    out = subprocess.run([SLING, "report", result["run_dir"], "--json", "--formats", "png",
                          "--out", str(tmp_path / "report")], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["recovered_files"] == ["bag_0.mcap"]
    assert "did not close the bag" in (tmp_path / "report" / "summary.md").read_text()
    flush = RECORDER.param("flush_period").default
    recorded = {convert.stamp_ns(m.header.stamp) for topic, _, m in read_bag(result["bag_path"])
                if topic == "/" + names.STATE}
    must = {s.stamp_ns for wall, s in probe.states if wall < killed - flush - 0.3}
    assert must and must <= recorded
    assert report["summary"]["steps"] > 0


def test_a_node_stopped_when_sling_run_ends_is_continued_to_end_on_its_own_path(tmp_path):
    """The recorder stopped (SIGSTOP, as a debugger's Ctrl-Z) mid-deployment, then
    Ctrl-C to `sling run`: the recorder is continued to take its SIGINT and closes
    its bag (not killed after the grace with the bag left for recovery); the drivers
    hold."""
    domain = explicit_domain()
    with drivers(tmp_path, domain), Probe(domain) as probe:
        run = start_run(domain, "--runs-dir", str(tmp_path / "runs"))
        try:
            recorder = child(run, RECORDER.executable)
            wait_deploying(probe, run)
            os.kill(recorder, signal.SIGSTOP)
            run.send_signal(signal.SIGINT)
            code, result = finish(run)
        finally:
            end(run)
        assert code == 1 and result["outcome"] == "aborted", (result.get("error"), result.get("events"))
        assert result["node_exit_codes"][RECORDER.executable] == 0, result.get("node_logs")
        assert "killed_after_grace" not in result
        assert result["drivers_hold"]["why_not"] is None
        gone = time.monotonic()
        probe.spin_for(1.0)
        assert_held(probe.since(gone))
    recorded = read_run(Path(result["bag_path"]))
    assert not recorded.recovery.completed  # closed by the recorder, not left for recovery
    assert recorded.summary["outcome"] == "aborted"


def test_frozen_drivers_fail_the_run_within_seconds_naming_the_plant(tmp_path):
    domain = explicit_domain()
    with drivers(tmp_path, domain) as plant, Probe(domain) as probe:
        run = start_run(domain)
        try:
            wait_deploying(probe, run)
            plant.send_signal(signal.SIGSTOP)
            frozen = time.monotonic()
            code, result = finish(run)
            ended = time.monotonic()
        finally:
            plant.send_signal(signal.SIGCONT)
            end(run)
        assert code == 5 and result["outcome"] == "failed", (result.get("error"), result.get("violations"), result.get("events"))
        assert result["lost"].startswith("plant silent: no new state for ")
        assert "the motor drivers do not hold the sling: no state measured" in result["error"]
        assert ended - frozen < 30.0  # stale_timeout 2 s, then the bounded safe exit
        resumed = time.monotonic()  # thawed with no controller: their watchdog holds
        # (frozen for up to 30 s, they may have to be discovered anew: seconds, not at once)
        probe.spin_until(lambda: probe.since(resumed), 15.0, "a state from the thawed drivers")
        first = time.monotonic()
        probe.spin_for(1.5)
        assert_held(probe.since(first + 0.5))


def test_killed_drivers_fail_the_run_within_seconds_naming_the_plant(tmp_path):
    """The drivers' process SIGKILLed mid-deployment (on a rig, the drive hardware's
    own watchdog is then all that is left): `sling run` ends failed, exit 5, within
    seconds, naming the silent plant, its JSON printed."""
    domain = explicit_domain()
    with drivers(tmp_path, domain) as plant, Probe(domain) as probe:
        run = start_run(domain)
        try:
            wait_deploying(probe, run)
            plant.kill()
            killed = time.monotonic()
            code, result = finish(run)
            ended = time.monotonic()
        finally:
            end(run)
        assert code == 5 and result["outcome"] == "failed", (result.get("error"), result.get("violations"), result.get("events"))
        assert result["lost"].startswith("plant silent: no new state for ")
        assert "the motor drivers do not hold the sling: no state measured" in result["error"]
        assert not result["completed"] and ended - killed < 30.0


def test_the_timeout_aborts_and_leaves_the_drivers_holding(tmp_path):
    domain = explicit_domain()
    with drivers(tmp_path, domain), Probe(domain) as probe:
        run = start_run(domain, "--timeout", "4")
        try:
            code, result = finish(run)
        finally:
            end(run)
        assert code == 3 and result["outcome"] == "aborted", (result.get("error"), result.get("violations"), result.get("events"))
        assert result["error"].startswith("mission not finished within the --timeout")
        assert result["drivers_hold"]["why_not"] is None
        gone = time.monotonic()
        probe.spin_for(1.5)
        held = probe.since(gone)
        assert_held(held)
        assert held[0].state.length < FINAL
