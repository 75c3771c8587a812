"""What the backend tests share: the lab mission, a rig file on a bus channel of
the test's own, a backend brought up against its emulator, cycles under a
command, and the checks every backend must pass the same way."""
from __future__ import annotations

import math
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

from sling_ros.core.phases import prepare
from sling_ros.drives.monitor import FeedbackMonitor
from sling_ros.drives.rig import load_rig, rig_from_dict
from tests.conftest import mission

LAB = mission("lab_ideal")
SETUP = prepare(LAB)


def rig_on(path: Path, channel: str | None = None, **changes):
    """The rig file at `path` (on python-can's virtual `channel` if given), with
    `section__key=value` changes."""
    data = load_rig(path).to_dict()
    if channel is not None:
        data["bus"].update(interface="virtual", channel=channel)
    for key, value in changes.items():
        section, name = key.split("__")
        data[section][name] = value
    return rig_from_dict(data, str(path))


def changed(path: Path, change: dict) -> dict:
    """The rig file's mapping with `change` (a section's keys updated, or a top key)."""
    data = load_rig(path).to_dict()
    for key, value in change.items():
        if isinstance(value, dict):
            data[key].update(value)
        else:
            data[key] = value
    return data


@contextmanager
def on_bench(emulator_class, backend_class, rig, backend_rig=None):
    """(emulator, backend) of `rig`, both closed afterwards; the backend may see
    another rig file than the drives hold (`backend_rig`)."""
    emulator = emulator_class(rig, LAB)
    backend = backend_class(backend_rig or rig, LAB.control_period)
    try:
        yield emulator, backend
    finally:
        backend.close()
        emulator.close()


def activate(backend) -> None:
    ic = SETUP.initial.state
    backend.configure()
    backend.activate(ic.length, ic.theta)


def cycle(backend, seconds: float, torque: float = 0.0, rate: float = 0.0,
          pause: float = LAB.control_period / 2):
    """Cycle the backend for `seconds`, commanding (torque, rate) after each sample."""
    samples = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        samples.append(backend.cycle())
        backend.command(torque, rate)
        time.sleep(pause)
    return samples


def wait_for(condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


def assert_quick_stop_ramps_the_hub_and_holds_the_winch(emulator, backend, pause=None) -> None:
    """From the plant's own states: the winch at rest, the hub decelerating at
    quick_stop_decel, whatever is commanded meanwhile."""
    pause = LAB.control_period / 2 if pause is None else pause
    activate(backend)
    cycle(backend, 0.3, torque=0.01, rate=0.05, pause=pause)
    backend.quick_stop()
    cycle(backend, 0.2, torque=0.05, rate=0.2, pause=pause)  # ignored while it stops
    before = emulator.true_state()
    cycle(backend, 0.5, pause=pause)
    after = emulator.true_state()
    assert before["length_rate"] == after["length_rate"] == 0.0
    decel = (before["theta_dot"] - after["theta_dot"]) / (after["time"] - before["time"])
    assert decel == pytest.approx(backend.rig.hub.quick_stop_decel, rel=0.05)
    assert not any(s.operating for s in backend.status().values())


def assert_a_tether_past_the_model_leaves_the_drives_working(emulator, backend) -> None:
    """The 5 mm lab tether reeled in at 5 cm/s wraps on the hub and reaches it within
    0.1 s: the emulated rig carries on as a cut tether (the taut equations reached NaN
    and stopped the emulator's cycle, its watchdogs with it), and the drives still
    stop it: the winch at rest, the hub decelerating at quick_stop_decel (whichever
    way it turns: the swing of a tether reeled in on the taut equations, past 91 deg,
    may have reversed it)."""
    activate(backend)
    samples = cycle(backend, 0.4, rate=-0.05)
    truth = emulator.true_state()
    assert "no longer describe the sling" in truth["slack"] and truth["cut"]
    assert all(math.isfinite(v) for v in (*samples[-1].state, samples[-1].tension))
    assert truth["tension"] == 0.0 and 0.0 <= truth["length"] < LAB.initial_length
    backend.quick_stop()
    cycle(backend, 0.2)
    before = emulator.true_state()
    cycle(backend, 0.5)
    after = emulator.true_state()
    assert before["length_rate"] == after["length_rate"] == 0.0
    slowed = abs(before["theta_dot"]) - abs(after["theta_dot"])
    assert slowed / (after["time"] - before["time"]) == pytest.approx(
        backend.rig.hub.quick_stop_decel, rel=0.05)


def assert_a_frozen_encoder_of_a_moving_axis_is_found(emulator, backend) -> None:
    activate(backend)
    monitor = FeedbackMonitor(backend.rig, LAB.control_period)
    for sample in cycle(backend, 0.2, rate=0.05):
        assert monitor.check(sample, backend.status()) == ""
    emulator.freeze("winch")
    found = ""
    for _ in range(10):
        found = found or monitor.check(backend.cycle(), backend.status())
        backend.command(0.0, 0.05)
    assert found.startswith("winch encoder frozen")


def assert_the_controllers_error_frames_are_read(emulator, backend) -> None:
    """The host's CAN controller's error frames, as socketcan delivers them: its state
    and error counters read; bus off is a problem (the drives must stop), a restart
    ends it."""
    activate(backend)
    errors = backend.bus_errors
    assert errors.values() == {"bus_state": "error active", "bus_error_frames": 0,
                               "bus_tx_error_counter": 0, "bus_rx_error_counter": 0}
    emulator.bus_error("passive")
    wait_for(lambda: errors.state == "error passive", 1.0, "the error-passive frame")
    assert errors.tx_errors == 128 and errors.problem() == ""
    emulator.bus_error("off")
    wait_for(lambda: errors.state == "bus off", 1.0, "the bus-off frame")
    assert errors.problem() == "CAN bus off: the host's CAN controller sends nothing"
    emulator.bus_error("restarted")
    wait_for(lambda: errors.state == "error active", 1.0, "the restart frame")
    assert errors.problem() == "" and errors.frames == 3 and errors.tx_errors == 0
    cycle(backend, 0.1)  # the drives' own frames go on as before
