"""The drive node's feedback checks on samples made here: missed cycles count
toward a lost drive, never toward a frozen encoder; the bus's error frames read."""
from __future__ import annotations

import can

from sling_ros.core.dynamics import SlingState
from sling_ros.drives.drive import BusErrors, RigSample
from sling_ros.drives.monitor import FROZEN_CYCLES, FeedbackMonitor
from sling_ros.drives.rig import HUB, load_rig
from tests.conftest import CONFIG

RIG = load_rig(CONFIG / "drives" / "cia402_emulated.yaml")
DT = 0.01


def sample(k: int, missing: tuple[str, ...] = ()) -> RigSample:
    """The hub turning at 3 rad/s, k periods on."""
    return RigSample(k * DT, SlingState(3.0 * k * DT, 3.0, 1.5, 0.0, 0.5, 0.1), 0.01, 0.4,
                     missing)


def test_missed_cycles_repeating_the_last_values_are_not_a_frozen_encoder():
    lost = RIG.timing["lost_after_missed"]
    assert lost > FROZEN_CYCLES  # the case: the emulated rig allows more misses than that
    monitor = FeedbackMonitor(RIG, DT)
    assert monitor.check(sample(0), {}) == monitor.check(sample(1), {}) == ""
    stale = [monitor.check(sample(1, missing=(HUB,)), {}) for _ in range(lost - 1)]
    assert stale == [""] * (lost - 1)
    assert monitor.check(sample(lost + 1), {}) == ""  # fresh again, and it moved
    assert monitor.measurable


def test_a_drive_missing_lost_after_missed_cycles_running_is_lost():
    lost = RIG.timing["lost_after_missed"]
    monitor = FeedbackMonitor(RIG, DT)
    monitor.check(sample(0), {})
    problems = [monitor.check(sample(1, missing=(HUB,)), {}) for _ in range(lost)]
    assert problems[:-1] == [""] * (lost - 1)
    assert problems[-1] == f"hub: no feedback for {lost} cycles running (timing.lost_after_missed)"


def test_an_encoder_whose_fresh_position_stays_put_while_it_moves_is_frozen():
    monitor = FeedbackMonitor(RIG, DT)
    problems = [monitor.check(sample(0), {}) for _ in range(FROZEN_CYCLES + 1)]
    assert problems[-1].startswith("hub encoder frozen: position unchanged for 5 cycles")
    assert not monitor.measurable


def test_error_frames_are_read_as_linux_can_error_h_lays_them_out():
    """Frames written from the kernel's layout (not by error_frame): the class in
    the id, the controller's problem in data[1], TX and RX counters in data[6:8]."""
    errors = BusErrors()
    errors(can.Message(arbitration_id=0x123, data=bytes(8)))  # not an error frame
    assert errors.frames == 0
    # CAN_ERR_CRTL | CAN_ERR_CNT, CAN_ERR_CRTL_TX_WARNING, TX 97, RX 3
    errors(can.Message(arbitration_id=0x204, is_error_frame=True, is_extended_id=False,
                       data=bytes([0, 0x08, 0, 0, 0, 0, 97, 3])))
    assert (errors.state, errors.tx_errors, errors.rx_errors) == ("error warning", 97, 3)
    # CAN_ERR_CRTL | CAN_ERR_CNT, CAN_ERR_CRTL_RX_PASSIVE, TX 12, RX 130
    errors(can.Message(arbitration_id=0x204, is_error_frame=True, is_extended_id=False,
                       data=bytes([0, 0x10, 0, 0, 0, 0, 12, 130])))
    assert (errors.state, errors.tx_errors, errors.rx_errors) == ("error passive", 12, 130)
    # CAN_ERR_PROT alone (a bit error): counted, the state and the counters kept
    errors(can.Message(arbitration_id=0x08, is_error_frame=True, is_extended_id=False,
                       data=bytes([0, 0, 0x04, 0, 0, 0, 0, 0])))
    assert (errors.frames, errors.state, errors.rx_errors) == (3, "error passive", 130)
    assert errors.problem() == ""
    errors(can.Message(arbitration_id=0x40, is_error_frame=True, is_extended_id=False,
                       data=bytes(8)))  # CAN_ERR_BUSOFF
    assert errors.state == "bus off" and errors.problem().startswith("CAN bus off")
    # CAN_ERR_RESTARTED | CAN_ERR_CRTL, CAN_ERR_CRTL_ACTIVE: back to error active
    errors(can.Message(arbitration_id=0x104, is_error_frame=True, is_extended_id=False,
                       data=bytes([0, 0x40, 0, 0, 0, 0, 0, 0])))
    assert errors.state == "error active" and errors.problem() == ""
