"""The ODrive CANSimple backend against its emulator, in one process on python-can's
virtual bus (each test a channel of its own): bring-up, setpoints, the watchdog,
faults. What the rig does is read from the emulator's own plant and axes, not from
what the driver says."""
from __future__ import annotations

import time

import pytest

from sling_ros.core.errors import ConfigError
from sling_ros.drives.drive import DriveError
from sling_ros.drives.monitor import FeedbackMonitor
from sling_ros.drives.odrive import (CLOSED_LOOP, IDLE, TORQUE_CONTROL, VELOCITY_CONTROL,
                                     WATCHDOG_TIMER_EXPIRED, OdriveBackend, explain_errors)
from sling_ros.drives.odrive_emulator import EmulatedOdriveRig
from sling_ros.drives.rig import rig_from_dict
from tests.conftest import CONFIG
from tests.drives.bench import (LAB, SETUP, activate,
                                assert_a_frozen_encoder_of_a_moving_axis_is_found,
                                assert_a_tether_past_the_model_leaves_the_drives_working,
                                assert_the_controllers_error_frames_are_read,
                                assert_quick_stop_ramps_the_hub_and_holds_the_winch, changed, cycle,
                                on_bench, rig_on, wait_for)

RIG = CONFIG / "drives" / "odrive_emulated.yaml"


@pytest.fixture
def bench(request):
    """(emulated rig, backend) on a channel of the test's own."""
    with on_bench(EmulatedOdriveRig, OdriveBackend, rig_on(RIG, request.node.name)) as pair:
        yield pair


def test_bring_up_configures_every_node_and_enables_both_axes_in_their_modes(bench):
    emulator, backend = bench
    identity = backend.configure()
    assert identity["hub"] == {"firmware": "0.6.10", "hardware": "6.2.0"}
    hub, winch, angle = (emulator.axes[n] for n in ("hub", "winch", "tether_angle"))
    # what the drives hold now, as written over RxSdo (and read back by the driver)
    assert hub.settings["enable_watchdog"] and winch.settings["enable_watchdog"]
    assert winch.settings["watchdog_timeout"] == pytest.approx(0.5)
    assert winch.settings["brake_gpio_num"] == 3
    assert angle.settings["encoder_msg_rate_ms"] == 10 and not angle.settings["enable_watchdog"]
    assert (hub.control_mode, winch.control_mode) == (TORQUE_CONTROL, VELOCITY_CONTROL)
    assert hub.state == winch.state == IDLE
    ic = SETUP.initial.state
    backend.activate(ic.length, ic.theta)
    assert hub.state == winch.state == CLOSED_LOOP and angle.state == IDLE
    assert all(s.operating for s in backend.status().values())
    sample = backend.cycle()
    assert sample.missing == ()
    assert sample.state.length == pytest.approx(ic.length, abs=2e-6)
    assert sample.state.theta_dot == pytest.approx(ic.theta_dot, abs=1e-3)
    assert sample.state.phi == pytest.approx(ic.phi, abs=2e-3)  # 4096 counts a turn


def test_setpoints_move_the_plant_and_feedback_follows_it(bench):
    emulator, backend = bench
    activate(backend)
    samples = cycle(backend, 0.5, torque=0.01, rate=0.05)
    truth = emulator.true_state()
    assert truth["length_rate"] == pytest.approx(0.05, rel=1e-6)  # the winch obeyed
    last = samples[-1].state
    assert last.length == pytest.approx(truth["length"], abs=0.05 * 0.02)  # within a period
    assert samples[-1].torque == pytest.approx(0.01, rel=1e-6)  # Get_Torques: float, no quantum
    assert samples[-1].tension == pytest.approx(truth["tension"], abs=0.01)


def test_another_firmware_is_refused_before_anything_moves(request):
    backend_rig = rig_on(RIG, request.node.name, odrive__firmware="0.6.9")
    with on_bench(EmulatedOdriveRig, OdriveBackend, rig_on(RIG, request.node.name),
                  backend_rig) as (emulator, backend):
        with pytest.raises(DriveError, match=r"hub \(node 1\): firmware 0.6.10, the rig file's "
                                             r"endpoint ids are of odrive.firmware 0.6.9"):
            backend.configure()
        assert not emulator.axes["hub"].settings["enable_watchdog"]  # nothing written


def test_an_endpoint_the_drive_does_not_have_is_named(request):
    backend_rig = rig_on(RIG, request.node.name, odrive__heartbeat_msg_rate_ms=999,
                         timing__sdo_timeout=0.2)
    with on_bench(EmulatedOdriveRig, OdriveBackend, rig_on(RIG, request.node.name),
                  backend_rig) as (emulator, backend):
        with pytest.raises(DriveError, match=r"no TxSdo answer for endpoint 999 "
                                             r"\(heartbeat_msg_rate_ms\) within 0.2 s"):
            backend.configure()


def test_no_node_on_the_bus_is_named_within_the_boot_timeout(request):
    backend = OdriveBackend(rig_on(RIG, request.node.name, timing__boot_timeout=0.3), LAB.control_period)
    try:
        with pytest.raises(DriveError, match=r"hub \(node 1\): no heartbeat within 0.3 s"):
            backend.configure()
    finally:
        backend.close()


def test_a_dead_driver_starves_the_watchdog_the_winch_brakes_and_the_hub_coasts(bench):
    emulator, backend = bench
    activate(backend)
    cycle(backend, 0.3, torque=0.005, rate=0.05)
    assert emulator.true_state()["length_rate"] > 0.04
    stopped = time.monotonic()
    backend.close()  # no more setpoints: as a driver that died
    timeout = backend.rig.timing["heartbeat_timeout"]
    wait_for(lambda: emulator.true_state()["winch_state"] == "IDLE", timeout + 1.0,
             "the watchdog's expiry")
    assert time.monotonic() - stopped >= timeout - 0.02  # not before its timeout
    truth = emulator.true_state()
    assert truth["winch_error"] & WATCHDOG_TIMER_EXPIRED and truth["hub_state"] == "IDLE"
    time.sleep(0.1)
    after = emulator.true_state()
    assert after["winch_braked"] and after["length_rate"] == 0.0
    assert after["length"] == pytest.approx(truth["length"], abs=1e-9)  # held, not paid out
    assert after["torque"] == 0.0  # the hub coasts


def test_an_axis_error_is_explained_and_clear_errors_does_not_re_enable(bench):
    emulator, backend = bench
    activate(backend)
    monitor = FeedbackMonitor(backend.rig, LAB.control_period)
    emulator.fault("hub", 0x1000)
    wait_for(lambda: backend.status()["hub"].faulted, 1.0, "the heartbeat's axis error")
    problem = monitor.check(backend.cycle(), backend.status())
    assert problem == "hub drive in IDLE, axis error 0x00001000 CURRENT_LIMIT_VIOLATION"
    with pytest.raises(DriveError, match="hub: axis error 0x00001000 .* recover"):
        backend.enable()
    backend.fault_reset()
    assert emulator.axes["hub"].error == 0 and emulator.axes["hub"].state == IDLE
    assert emulator.axes["winch"].state == IDLE  # idled too: nothing left half enabled
    cycle(backend, 0.2, rate=0.05)  # setpoints do not enable it either
    assert emulator.true_state()["hub_state"] == "IDLE" and emulator.true_state()["winch_braked"]
    backend.enable()  # the operator's explicit enable
    assert emulator.axes["hub"].state == emulator.axes["winch"].state == CLOSED_LOOP


def test_quick_stop_ramps_the_hub_down_and_holds_the_winch(bench):
    assert_quick_stop_ramps_the_hub_and_holds_the_winch(*bench)


def test_bus_silence_is_missing_feedback_and_the_watchdog_stops_the_axes(bench):
    emulator, backend = bench
    activate(backend)
    monitor = FeedbackMonitor(backend.rig, LAB.control_period)
    cycle(backend, 0.2, rate=0.05)
    emulator.silence()
    lost = backend.rig.timing["lost_after_missed"]
    problems = [monitor.check(backend.cycle(), backend.status()) for _ in range(lost + 1)]
    assert f"hub: no feedback for {lost} cycles running (timing.lost_after_missed)" in problems, \
        problems
    # the axes hear no setpoints either: their watchdog idles them, the winch brakes
    wait_for(lambda: emulator.true_state()["winch_state"] == "IDLE",
             backend.rig.timing["heartbeat_timeout"] + 1.0, "the watchdog's expiry")
    wait_for(lambda: emulator.true_state()["length_rate"] == 0.0, 0.1, "the winch braked")


def test_a_tether_past_the_model_leaves_the_drives_working(bench):
    assert_a_tether_past_the_model_leaves_the_drives_working(*bench)


def test_a_frozen_encoder_of_a_moving_axis_is_found(bench):
    assert_a_frozen_encoder_of_a_moving_axis_is_found(*bench)


def test_the_controllers_error_frames_are_read(bench):
    assert_the_controllers_error_frames_are_read(*bench)


def test_axis_errors_are_named_bit_by_bit():
    assert explain_errors(0x01000020) == "0x01000020 DRV_FAULT | WATCHDOG_TIMER_EXPIRED"
    assert explain_errors(0x00800000) == "0x00800000 0x00800000"  # no name in 0.6


@pytest.mark.parametrize("change, message", [
    ({"winch": {"brake_gpio": None}}, "missing key winch.brake_gpio: an ODrive axis coasts"),
    ({"hub": {"node_id": 64}}, "each in [1, 63] (CANSimple)"),
    ({"tether_angle": {"node_id": 2}}, "the node ids must differ"),
    ({"tether_angle": {"drive": "hub"}}, "tether_angle.drive = 'hub' with backend odrive: must "
                                         "be 'node'"),
    ({"tension": {"can_id": 0x41}}, "tension.can_id = 0x041: one of node 2's CANSimple ids"),
    ({"odrive": {"enable_watchdog": None}}, "missing key(s) odrive.enable_watchdog: the drives' "
                                            "firmware release and the endpoint ids"),
    ({"odrive": {"firmware": "latest"}}, "odrive.firmware = 'latest': must be major.minor"),
    ({"backend": "cia402"}, "tether_angle.drive = 'node' with backend cia402"),
])
def test_a_bad_odrive_rig_file_is_refused_naming_the_key(change, message):
    with pytest.raises(ConfigError) as err:
        rig_from_dict(changed(RIG, change), str(RIG))
    assert message in str(err.value)
