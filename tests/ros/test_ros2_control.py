"""The ros2_control backend against stand-ins that speak exactly the messages of
ros2_control's controllers (joint_state_broadcaster, a force-torque broadcaster,
JointGroupEffortController, JointGroupVelocityController), in one process: the
stand-ins on an rclpy context of their own, the backend on the default one, both
on a ROS domain of the test's own. What the rig does is read from the stand-ins'
plant."""
from __future__ import annotations

import os
from functools import partial

import pytest
import rclpy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from sling_ros.drives.drive import DriveError
from sling_ros.launcher.processes import ros_domain
from sling_ros.ros.ros2_control import Ros2ControlBackend
from sling_ros.ros.ros2_control_emulator import EmulatedRos2ControlRig
from tests.conftest import CONFIG
from tests.drives.bench import SETUP, activate
from tests.drives.bench import assert_quick_stop_ramps_the_hub_and_holds_the_winch
from tests.drives.bench import cycle as paced
from tests.drives.bench import on_bench, rig_on, wait_for

RIG = CONFIG / "drives" / "ros2_control_emulated.yaml"
BACKEND = partial(Ros2ControlBackend, setup=SETUP)


def cycle(backend, seconds: float, torque: float = 0.0, rate: float = 0.0):
    """Cycles at the stand-ins' own pace (each waits for the next joint states)."""
    return paced(backend, seconds, torque, rate, pause=0.0)


@pytest.fixture
def domain():
    with ros_domain(None) as d:
        os.environ["ROS_DOMAIN_ID"] = str(d)
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        rclpy.init()
        try:
            yield d
        finally:
            rclpy.try_shutdown()


@pytest.fixture
def bench(domain):
    with on_bench(EmulatedRos2ControlRig, BACKEND, rig_on(RIG)) as pair:
        yield pair


def test_bring_up_finds_the_broadcasters_and_controllers_and_reads_the_sling(bench):
    emulator, backend = bench
    identity = backend.configure()
    assert identity["winch"] == {"joint": "reel_joint", "controller": "winch_velocity_controller"}
    ic = SETUP.initial.state
    backend.activate(ic.length, ic.theta)
    sample = backend.cycle()
    assert sample.missing == ()
    assert sample.state.length == pytest.approx(ic.length, abs=2e-6)
    assert sample.state.theta_dot == pytest.approx(ic.theta_dot, abs=1e-3)
    assert sample.state.phi == pytest.approx(ic.phi, abs=2e-3)


def test_commands_reach_the_controllers_and_move_the_plant(bench):
    emulator, backend = bench
    activate(backend)
    samples = cycle(backend, 0.5, torque=0.01, rate=0.05)
    truth = emulator.true_state()
    assert truth["length_rate"] == pytest.approx(0.05, rel=1e-9)  # 5 rad/s at the drum
    assert truth["torque"] == pytest.approx(0.01, rel=1e-9)
    assert samples[-1].state.length == pytest.approx(truth["length"], abs=0.05 * 0.03)
    assert samples[-1].tension == pytest.approx(truth["tension"], abs=0.01)
    assert emulator.true_state()["refused_commands"] == 0


def test_a_controller_that_is_not_there_is_named_within_the_boot_timeout(domain):
    backend_rig = rig_on(RIG, ros2_control__winch_controller="reel_controller",
                         timing__boot_timeout=1.0)
    with on_bench(EmulatedRos2ControlRig, BACKEND, rig_on(RIG), backend_rig) as (_, backend):
        with pytest.raises(DriveError, match=r"no reel_controller subscribed to "
                                             r"/reel_controller/commands within 1 s"):
            backend.configure()


def test_a_joint_the_broadcaster_does_not_have_is_named(domain):
    backend_rig = rig_on(RIG, ros2_control__swing_joint="tether_joint")
    with on_bench(EmulatedRos2ControlRig, BACKEND, rig_on(RIG), backend_rig) as (_, backend):
        with pytest.raises(DriveError, match=r"no position and velocity of joint 'tether_joint' "
                                             r"\(ros2_control.swing_joint\)"):
            backend.configure()


def test_a_forged_joint_state_or_command_publisher_stops_the_cycle(bench):
    emulator, backend = bench
    activate(backend)
    cycle(backend, 0.2, rate=0.05)
    forger = rclpy.create_node("forger")
    try:
        pub = forger.create_publisher(JointState, "/joint_states", 10)
        wait_for(lambda: backend.node.count_publishers("/joint_states") > 1, 5.0, "discovery")
        with pytest.raises(DriveError, match="foreign publisher.*/joint_states from forger"):
            cycle(backend, 1.0, rate=0.05)
        forger.destroy_publisher(pub)
        wait_for(lambda: backend.node.count_publishers("/joint_states") == 1, 5.0, "undiscovery")
        cycle(backend, 0.1, rate=0.05)  # trusted again
        forger.create_publisher(Float64MultiArray, "/hub_effort_controller/commands", 10)
        wait_for(lambda: backend.node.count_publishers("/hub_effort_controller/commands") > 1,
                 5.0, "discovery")
        with pytest.raises(DriveError, match="/hub_effort_controller/commands from forger"):
            cycle(backend, 1.0, rate=0.05)
    finally:
        forger.destroy_node()


def test_quick_stop_ramps_the_hub_down_and_holds_the_winch_then_disable_coasts(bench):
    emulator, backend = bench
    assert_quick_stop_ramps_the_hub_and_holds_the_winch(emulator, backend, pause=0.0)
    backend.disable()
    wait_for(lambda: emulator.true_state()["torque"] == 0.0, 1.0, "the hub's torque off")
    assert emulator.true_state()["length_rate"] == 0.0


def test_the_stand_in_controllers_refuse_a_command_of_the_wrong_length(bench):
    emulator, backend = bench
    activate(backend)
    # the stand-in's side of discovery too: a message sent before its subscription has
    # matched the publisher is lost (once in CI)
    hub_controller = emulator.controllers[0]
    wait_for(lambda: hub_controller.count_publishers(backend.hub_topic) > 0, 5.0,
             "the hub controller matching the driver")
    backend.hub_pub.publish(Float64MultiArray(data=[0.01, 0.02]))
    wait_for(lambda: emulator.true_state()["refused_commands"] == 1, 2.0, "the refusal")
    assert not emulator.moving  # nothing was applied
