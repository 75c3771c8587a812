"""sling_drive_node in one process with the emulated rig on python-can's virtual bus:
its lifecycle, the operator's services after a drive fault, and what it publishes.
What the rig does is read from the emulator's own plant."""
from __future__ import annotations

import os
import threading
import time

import pytest
import rclpy
import yaml
from rclpy.executors import SingleThreadedExecutor
from builtin_interfaces.msg import Time
from rclpy.lifecycle import TransitionCallbackReturn
from std_srvs.srv import Trigger

from sling_ros.core.plant import Plant
from sling_ros.drives.cia402 import ENABLED, QUICK_STOP_ACTIVE, SWITCH_ON_DISABLED
from sling_ros.drives.cia402_emulator import EmulatedCia402Rig
from sling_ros.drives.rig import load_rig, rig_from_dict
from sling_ros.launcher.processes import graph_params, ros_domain
from sling_ros.nodes import DRIVE
from sling_ros.ros import convert
import sling_drive_node.node as drive_module
from sling_drive_node.node import DriveNode
from tests.conftest import CONFIG, mission

LAB = mission("lab_ideal")
SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE


@pytest.fixture
def rig_path(tmp_path, request):
    data = load_rig(CONFIG / "drives" / "cia402_emulated.yaml").to_dict()
    data["bus"].update(interface="virtual", channel=request.node.name)
    data["eds"] = str((CONFIG / "drives" / data["eds"]).resolve())
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture
def drive_node(tmp_path, rig_path):
    with ros_domain(None) as domain:
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        params = graph_params(LAB, "hil", options={"rig": str(rig_path)}, specs=(DRIVE,))
        path = tmp_path / "params.yaml"
        path.write_text(params.text())
        rclpy.init(args=["--ros-args", "--params-file", str(path)])
        emulator = EmulatedCia402Rig(rig_from_dict(load_rig(rig_path).to_dict(), str(rig_path)), LAB)
        node = DriveNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        try:
            yield node, emulator, executor
        finally:
            node.destroy_node()
            emulator.close()
            rclpy.try_shutdown()


def state(node) -> str:
    return node._state_machine.current_state[1]


def call(node, executor, service: str):
    client = node.create_client(Trigger, f"{DRIVE.name}/{service}")
    assert client.wait_for_service(timeout_sec=5.0)
    future = client.call_async(Trigger.Request())
    executor.spin_until_future_complete(future, timeout_sec=10.0)
    assert future.done(), f"no answer from {service}"
    return future.result()


def wait_for(condition, timeout: float, what: str, executor=None) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        if executor is not None:
            executor.spin_once(timeout_sec=0.01)
        else:
            time.sleep(0.01)


def test_a_fault_stops_commands_until_recover_and_an_explicit_enable(drive_node):
    node, emulator, executor = drive_node
    assert node.trigger_configure() == SUCCESS and state(node) == "inactive"
    assert node.trigger_activate() == SUCCESS and state(node) == "active"
    wait_for(lambda: node.published >= 2, 5.0, "states before the first command", executor)
    assert {d.state for d in emulator.drives.values()} == {ENABLED}

    emulator.fault("hub", 0x2310)
    wait_for(lambda: node.problem, 5.0, "the fault seen", executor)
    assert node.problem.startswith("hub drive in FAULT, EMCY 0x2310")
    wait_for(lambda: emulator.drives["winch"].state == QUICK_STOP_ACTIVE, 2.0,
             "the node's quick stop of the winch", executor)  # set after the problem
    answer = call(node, executor, "recover")
    assert answer.success and "enable is separate" in answer.message
    time.sleep(0.3)  # nothing re-enables by itself
    assert {d.state for d in emulator.drives.values()} == {SWITCH_ON_DISABLED}
    assert node.problem  # still stopped: the operator has not enabled
    assert call(node, executor, "enable").success
    assert {d.state for d in emulator.drives.values()} == {ENABLED} and not node.problem
    assert call(node, executor, "halt").success
    wait_for(lambda: emulator.drives["winch"].state == QUICK_STOP_ACTIVE, 2.0, "the halt")
    assert node.trigger_deactivate() == SUCCESS and state(node) == "inactive"
    assert emulator.drives["hub"].state != ENABLED and emulator.drives["winch"].state != ENABLED


def test_configure_fails_naming_a_drive_that_is_not_there(drive_node):
    node, emulator, executor = drive_node
    emulator.close()  # no drives on the bus
    node.rig = rig_from_dict({**node.rig.to_dict(),
                              "timing": {**node.rig.timing, "boot_timeout": 0.3}}, node.rig.path)
    assert node.trigger_configure() == FAILURE and state(node) == "unconfigured"
    assert "no boot-up or heartbeat within 0.3 s" in node.problem
    assert node.backend is None  # the bus closed again
    answer = call(node, executor, "enable")
    assert not answer.success and answer.message == "not configured"


def test_a_hub_grabbed_during_the_safe_hold_stops_the_drives(drive_node):
    """The hold answers the rig's own states: a hub that will not keep the held rate
    (grabbed by hand here: the emulated plant's rate set to a third) is an error."""
    node, emulator, executor = drive_node
    assert node.trigger_configure() == SUCCESS and node.trigger_activate() == SUCCESS
    wait_for(lambda: node.published >= 2, 5.0, "states before the first command", executor)
    stamp = node.current[-1]
    node.on_command(convert.command_message(Time(sec=stamp // 10**9, nanosec=stamp % 10**9),
                                            0.0, 0.0))
    wait_for(lambda: node.holding, 2.0, "the hold after the command timeout")
    time.sleep(0.2)
    assert not node.problem  # it holds
    with emulator.lock:
        s = emulator.plant.state
        emulator.plant = Plant(emulator.plant.params, s._replace(theta_dot=s.theta_dot / 3))
    wait_for(lambda: node.problem, 1.0, "the hold found not holding")
    assert node.problem.startswith("the safe hold does not hold: hub at"), node.problem
    wait_for(lambda: emulator.drives["winch"].state == QUICK_STOP_ACTIVE, 2.0,
             "the drives' quick stop")


def test_a_command_that_comes_as_a_hold_begins_leaves_no_stale_hold(drive_node, monkeypatch):
    """A valid command ends the hold, and the next hold holds the rate it begins at,
    even when the command comes from the executor just as the cycle thread begins
    the hold. Unserialised, that once left the first hold's 3 rad/s as the target
    of a hold begun at 6 rad/s, and the drives quick-stopped on it."""
    node, emulator, executor = drive_node
    assert node.trigger_configure() == SUCCESS and node.trigger_activate() == SUCCESS
    wait_for(lambda: node.published >= 2, 5.0, "states before the first command", executor)

    def answer() -> None:
        stamp = node.current[-1]
        node.on_command(convert.command_message(Time(sec=stamp // 10**9, nanosec=stamp % 10**9),
                                                0.0, 0.0))

    racing, begun = [], []  # the racing command's thread; (hold, its rate) as holds begin
    predict = drive_module.state_after

    def command_comes_now(*args, **kwargs):  # in the cycle thread, as a hold goes on
        if not begun or begun[-1][0] != node.watchdog_events:  # this hold has just begun
            begun.append((node.watchdog_events, node.hold.rate))  # (not yet taken)
        if not racing:  # a command arrives from the executor
            racing.append(threading.Thread(target=answer))
            racing[0].start()
            racing[0].join(0.05)  # done at once, unless a lock holds it off
        return predict(*args, **kwargs)

    monkeypatch.setattr(drive_module, "state_after", command_comes_now)
    answer()  # the first command; none after it: the hold begins
    wait_for(lambda: racing and not racing[0].is_alive() and len(begun) >= 2, 2.0,
             "the racing command handled and a second hold begun")
    assert node.rejected == 0  # the racing command counted: it ended the first hold
    assert [rate for _, rate in begun[:2]] == [None, None], "a hold began with an old rate"


def test_a_refused_first_command_slips_the_start_by_a_period_not_the_wait(drive_node):
    """The controller's clock starts at the sample it answers. Once in CI the drive
    node refused that first answer (its publisher not yet named by discovery), the
    next sample came at the pre-start cadence, 168 ms on, and the open-loop schedule,
    that far ahead of the rig, wrapped the tether. A refused answer now brings a new
    sample a control period on, and the answer to it starts the mission."""
    node, emulator, executor = drive_node
    assert node.trigger_configure() == SUCCESS and node.trigger_activate() == SUCCESS
    wait_for(lambda: node.published >= 2, 5.0, "states before the first command", executor)
    pre_start = min(drive_module.RESEND_PERIOD, node.rig.timing["heartbeat_timeout"] / 3)
    node.commanders.foreign = lambda: ["a node not yet named by discovery"]  # as measured
    stamp, published = node.current[-1], node.published
    refused = time.monotonic()
    node.on_command(convert.command_message(Time(sec=stamp // 10**9, nanosec=stamp % 10**9),
                                            0.0, 0.1))
    assert node.foreign == 1 and not node.first_command.is_set()
    wait_for(lambda: node.published > published, pre_start, "a new sample")
    assert time.monotonic() - refused < pre_start / 2  # a period on, not the pre-start wait
    del node.commanders.foreign  # named now
    stamp = node.current[-1]
    node.on_command(convert.command_message(Time(sec=stamp // 10**9, nanosec=stamp % 10**9),
                                            0.0, 0.1))
    assert node.first_command.is_set() and node.mission_start == stamp * 1e-9
