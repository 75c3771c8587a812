"""The CiA-402 backend against its emulator, in one process on python-can's virtual
bus (each test a channel of its own): bring-up, the state machine, faults. What the
rig does is read from the emulator's own plant, not from what the driver says."""
from __future__ import annotations

import time
from pathlib import Path

import pytest

from sling_ros.core.errors import ConfigError
from sling_ros.drives.cia402 import (ENABLED, FAULT, QUICK_STOP_ACTIVE, SWITCH_ON_DISABLED,
                                     Cia402Backend, state_of)
from sling_ros.drives.drive import DriveError
from sling_ros.drives.cia402_emulator import EmulatedCia402Rig
from sling_ros.drives.monitor import FeedbackMonitor
from sling_ros.drives.rig import load_rig, rig_from_dict
from sling_ros.drives.scaling import Scaling, to_int32, unwrap
from tests.conftest import CONFIG
from tests.drives.bench import (LAB, SETUP, activate,
                                assert_a_frozen_encoder_of_a_moving_axis_is_found,
                                assert_a_tether_past_the_model_leaves_the_drives_working,
                                assert_the_controllers_error_frames_are_read, changed, cycle,
                                on_bench, rig_on, wait_for)

RIG = CONFIG / "drives" / "cia402_emulated.yaml"


@pytest.fixture
def bench(request):
    """(emulated rig, backend) on a channel of the test's own."""
    with on_bench(EmulatedCia402Rig, Cia402Backend, rig_on(RIG, request.node.name)) as pair:
        yield pair


def test_bring_up_from_power_on_enables_both_axes_in_their_cyclic_modes(bench):
    emulator, backend = bench
    identity = backend.configure()
    assert identity["hub"]["vendor_id"] == 0x534 and identity["winch"]["product_code"] == 0x402001
    ic = SETUP.initial.state
    backend.activate(ic.length, ic.theta)
    status = backend.status()
    assert status["hub"].state == status["winch"].state == ENABLED
    assert (status["hub"].mode, status["winch"].mode) == (10, 9)  # CST, CSV, read back
    # the PDO map the driver wrote is what the emulated drive transmits
    assert [v.index for v in emulator.drives["winch"].node.tpdo[3].map] == [0x2110]
    sample = backend.cycle()
    assert sample.missing == ()
    assert sample.state.length == pytest.approx(ic.length, abs=2e-6)
    assert sample.state.theta_dot == pytest.approx(ic.theta_dot, abs=1e-3)


def test_commands_move_the_plant_and_feedback_follows_it(bench):
    emulator, backend = bench
    activate(backend)
    samples = cycle(backend, 0.5, torque=0.01, rate=0.05)
    truth = emulator.true_state()
    assert truth["length_rate"] == pytest.approx(0.05, rel=1e-4)  # the winch obeyed
    last = samples[-1].state
    assert last.length == pytest.approx(truth["length"], abs=0.05 * 0.02)  # within a period
    assert samples[-1].torque == pytest.approx(0.01, abs=0.5e-3)  # one torque quantum


def test_the_rig_moves_from_the_sample_the_first_command_answers(bench):
    """The mission's clock starts at the sample the first command answers, so the
    stand lets the rig go as of it: the next SYNC's step covers the period since
    then under the zero targets in force, and the command acts from that SYNC on, a
    period late as every later one. Held for that period longer, the rig would run a
    period behind its stamps (the tabletop's tether angle then drifts past pi/2)."""
    emulator, backend = bench
    activate(backend)
    emulator.running = False  # the drives' own cycle off: SYNC alone steps the plant
    emulator.thread.join(1.0)
    answered = backend.cycle()  # on the stand: the mission's initial state
    assert emulator.true_state()["time"] == 0.0
    backend.command(0.0, 0.05)  # the first command, answering `answered`
    wait_for(lambda: all(d.commanded for d in emulator.drives.values()), 1.0, "the RPDOs")
    assert not emulator.moving  # let go at the next SYNC, before its step
    first = backend.cycle()  # a period since `answered`: moved under the zero targets
    truth = emulator.true_state()
    assert truth["time"] == pytest.approx(LAB.control_period, abs=1e-12)
    assert truth["length_rate"] == 0.0 and first.state.theta != answered.state.theta
    backend.command(0.0, 0.05)
    backend.cycle()  # the first command acts over the second period
    truth = emulator.true_state()
    assert truth["time"] == pytest.approx(2 * LAB.control_period, abs=1e-12)
    assert truth["length_rate"] == pytest.approx(0.05, rel=1e-4)  # in drive units
    assert truth["free_steps"] == 0


def test_a_wrong_identity_is_refused_before_anything_moves(request):
    rig = rig_on(RIG, request.node.name, hub__vendor_id=0x1234)
    with on_bench(EmulatedCia402Rig, Cia402Backend, rig) as (emulator, backend):
        with pytest.raises(DriveError, match="0x1018 vendor_id is 0x00000534, the rig file "
                                              "names 0x00001234"):
            backend.configure()
        assert emulator.drives["hub"].state == SWITCH_ON_DISABLED


def test_no_drive_on_the_bus_is_named_within_the_boot_timeout(request):
    rig = rig_on(RIG, request.node.name, timing__boot_timeout=0.3)
    backend = Cia402Backend(rig, LAB.control_period)
    try:
        with pytest.raises(DriveError, match=r"hub \(node 1\): no boot-up or heartbeat within 0.3 s"):
            backend.configure()
    finally:
        backend.close()


def test_an_emcy_fault_is_explained_and_recover_does_not_re_enable(bench):
    emulator, backend = bench
    activate(backend)
    monitor = FeedbackMonitor(backend.rig, LAB.control_period)
    emulator.fault("hub", 0x2310)  # CiA-301: continuous over-current
    wait_for(lambda: backend.status()["hub"].emcy, 1.0, "the EMCY")
    sample = backend.cycle()
    problem = monitor.check(sample, backend.status())
    assert problem.startswith("hub drive in FAULT, EMCY 0x2310")
    assert emulator.true_state()["torque"] == 0.0 or emulator.drives["hub"].state == FAULT
    backend.fault_reset()
    assert backend.axes["hub"].state() == SWITCH_ON_DISABLED
    cycle(backend, 0.2)  # cycles with commands do not enable it either
    assert emulator.drives["hub"].state == SWITCH_ON_DISABLED
    backend.enable()  # the operator's explicit enable
    assert emulator.drives["hub"].state == ENABLED


def test_enable_in_fault_is_refused_with_the_fault(bench):
    emulator, backend = bench
    activate(backend)
    emulator.fault("winch", 0x7305)
    wait_for(lambda: backend.status()["winch"].emcy, 1.0, "the EMCY")
    with pytest.raises(DriveError, match="winch: in FAULT .*0x7305.*recover"):
        backend.enable()


def test_a_master_lost_before_any_command_still_has_the_hub_ramped_down(bench):
    """The driver dies before the mission: the rig on its stand at its initial rate.
    Each drive's own quick stop acts on the rig all the same: the hub ramps to rest
    and the drive ends disabled (the emulator's stand lets go)."""
    emulator, backend = bench
    activate(backend)
    for _ in range(10):  # SYNCs, no command: the rig stays on its stand
        backend.cycle()
        time.sleep(LAB.control_period)
    start = emulator.true_state()
    assert not emulator.moving
    backend.close()
    rate, decel = start["theta_dot"], backend.rig.hub.quick_stop_decel
    # the drive's own cycle, without SYNC, steps the plant slower than the wall clock
    wait_for(lambda: emulator.true_state()["hub_state"] == SWITCH_ON_DISABLED,
             backend.rig.timing["heartbeat_timeout"] + 4.0 * rate / decel + 1.0,
             "the hub ramped to rest and disabled")
    end = emulator.true_state()
    assert abs(end["theta_dot"]) <= decel * LAB.control_period
    assert end["length"] == pytest.approx(start["length"], abs=1e-9)


def test_a_lost_master_heartbeat_makes_each_drive_quick_stop_by_itself(bench):
    emulator, backend = bench
    activate(backend)
    cycle(backend, 0.3, rate=0.05)
    assert emulator.true_state()["length_rate"] > 0.04
    backend.close()  # the master's heartbeat and SYNC stop: as a driver that died
    timeout = backend.rig.timing["heartbeat_timeout"]
    wait_for(lambda: emulator.true_state()["winch_state"] == QUICK_STOP_ACTIVE, timeout + 1.0,
             "the winch's quick stop")
    # the winch holds (brake) within the drive's next cycle: it does not pay out
    wait_for(lambda: emulator.true_state()["length_rate"] == 0.0, 0.1, "the winch stopped")
    truth = emulator.true_state()
    before = truth["theta_dot"]
    time.sleep(0.3)  # the hub ramps down at its quick-stop deceleration, by the drive's own cycle
    after = emulator.true_state()
    assert after["free_steps"] > 0 and after["theta_dot"] < before
    assert after["length"] == pytest.approx(truth["length"], abs=1e-9)


def test_bus_silence_is_missing_feedback_and_the_drives_stop(bench):
    emulator, backend = bench
    activate(backend)
    monitor = FeedbackMonitor(backend.rig, LAB.control_period)
    cycle(backend, 0.2, rate=0.05)
    emulator.silence()
    lost = backend.rig.timing["lost_after_missed"]
    problems = [monitor.check(backend.cycle(), backend.status()) for _ in range(lost + 2)]
    assert any(f"no feedback for {lost} cycles" in p or "no heartbeat" in p
               for p in problems), problems
    wait_for(lambda: emulator.true_state()["winch_state"] == QUICK_STOP_ACTIVE, 2.0,
             "the drives' own quick stop")
    wait_for(lambda: emulator.true_state()["length_rate"] == 0.0, 0.1, "the winch stopped")


def test_a_tether_past_the_model_leaves_the_drives_working(bench):
    assert_a_tether_past_the_model_leaves_the_drives_working(*bench)


def test_a_frozen_encoder_of_a_moving_axis_is_found(bench):
    assert_a_frozen_encoder_of_a_moving_axis_is_found(*bench)


def test_the_controllers_error_frames_are_read(bench):
    assert_the_controllers_error_frames_are_read(*bench)


def test_scaling_round_trips_and_int32_wraps():
    s = Scaling(load_rig(RIG))
    assert s.hub_torque(s.hub_torque_command(0.1234)) == pytest.approx(0.1234, abs=0.25e-3)
    assert s.hub_torque_command(10.0) == 1000  # saturates at max_torque
    assert s.length(s.winch_counts(0.7, 0.005), 0.005) == pytest.approx(0.7, abs=2e-6)
    assert unwrap(2**31 - 10, to_int32(2**31 + 5)) == 2**31 + 5
    assert state_of(0x0627) == ENABLED and state_of(0x0008) == FAULT


@pytest.mark.parametrize("change, message", [
    ({"backend": "profibus"}, "backend = 'profibus': must be one of cia402"),
    ({"hub": {"node_id": 0}}, "hub.node_id = 0: outside the allowed range (0, 127]"),
    ({"winch": {"node_id": 1}}, "the node ids must differ"),
    ({"hub": {"gear_ratio": -2}}, "hub.gear_ratio = -2: outside the allowed range (0, .inf)"),
    ({"hub": {"counts_per_rev": 4096.5}}, "hub.counts_per_rev = 4096.5: must be a whole number"),
    ({"winch": {"quick_stop": "ramp"}}, "winch.quick_stop = 'ramp': must be hold"),
    ({"winch": {"drum_radius": None}}, "missing key winch.drum_radius"),
    ({"bus": {"interface": "udp_multicast"}}, "bus.interface = 'udp_multicast': must be one of"),
    ({"bus": {"channel": "ws://10.0.0.5:54701/"}}, "a remote bus must be on this machine"),
    ({"timing": {"heartbeat_timeout": 0.06}}, "timing.heartbeat_timeout = 0.06: must be at least"),
    ({"tension": {"drive": "payload"}}, "tension.drive = 'payload': must be one of hub, winch"),
    ({"tension": {"sample_rate": 0}}, "tension.sample_rate = 0: outside the allowed range"),
    ({"emulated": "yes"}, "emulated = 'yes': must be true or false"),
    ({"eds": "missing.eds"}, "eds = 'missing.eds': no such file beside the rig file"),
    ({"hub": {"torque_constant": 1}}, "unknown key(s) hub.torque_constant"),
])
def test_a_bad_rig_file_is_refused_naming_the_key(tmp_path: Path, change, message):
    with pytest.raises(ConfigError) as err:
        rig_from_dict(changed(RIG, change), str(RIG))
    assert message in str(err.value)


@pytest.mark.parametrize("path", sorted((CONFIG / "drives").glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_rig_file_is_valid(path: Path):
    rig = load_rig(path)
    assert (rig.backend != "cia402" or rig.eds_path.is_file()) and rig.winch.quick_stop == "hold"


def test_a_rig_file_that_is_not_yaml_is_named(tmp_path: Path):
    bad = tmp_path / "rig.yaml"
    bad.write_text("backend: [cia402\n")
    with pytest.raises(ConfigError, match=f"rig file '{bad}' is not valid YAML"):
        load_rig(bad)
