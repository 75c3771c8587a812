"""Stand-ins for a rig that ros2_control drives, on the plant of
`drives.emulator.EmulatedPlant`: nodes that speak exactly the messages of
ros2_control's standard controllers, named as they are.

- `joint_state_broadcaster` publishes sensor_msgs/JointState on the rig's
  joint_states_topic: every joint with position, velocity and effort, in the
  order of the URDF's joint map (alphabetical), NaN for an interface a joint lacks
  (the swing joint has no effort).
- `tension_broadcaster` publishes the load cell as geometry_msgs/WrenchStamped (a
  force_torque_sensor_broadcaster), at the cell's sample rate.
- `<hub_controller>` and `<winch_controller>` subscribe std_msgs/Float64MultiArray
  on `~/commands`, as JointGroupEffortController and JointGroupVelocityController
  do: one entry per joint, a message of another length refused with an error, one
  with NaN dropped, the last command applied until the next (no timeout).

The controller manager's loop runs on the emulator's own clock at the control
period: read (the broadcaster publishes), update, write (the commands the
controllers hold), then the plant advances one period. The stand releases the
rig at the first command, as of the loop's last read (the state that command
answers, when the driver answered its latest). All on an rclpy context of its
own, so a test may run the driver's side in the same process.
"""
from __future__ import annotations

import math
import threading
import time

import rclpy
from geometry_msgs.msg import WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import qos_profile_system_default
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ..core.config import Mission
from ..drives.emulator import EmulatedPlant
from ..drives.rig import HUB, TETHER_ANGLE, WINCH, Rig
from . import names

ACTIVE, STOPPED = "active", "stopped"  # the controller manager's loop


class EmulatedRos2ControlRig(EmulatedPlant):
    def __init__(self, rig: Rig, mission: Mission):
        super().__init__(rig, mission)
        n = self.names = rig.ros2_control
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        make = lambda name: rclpy.create_node(name, context=self.context)  # noqa: E731
        qos = qos_profile_system_default
        self.broadcaster = make(n["broadcaster"])
        self.joint_pub = self.broadcaster.create_publisher(JointState, n["joint_states_topic"], qos)
        self.cell = make(n["tension_publisher"])
        self.tension_pub = self.cell.create_publisher(WrenchStamped, n["tension_topic"], qos)
        self.commands = {HUB: 0.0, WINCH: 0.0}  # what the controllers write (N m; rad/s)
        self.refused = 0
        self.controllers = []
        for axis, key in ((HUB, "hub_controller"), (WINCH, "winch_controller")):
            node = make(n[key])
            node.create_subscription(Float64MultiArray, names.controller_commands(n[key]),
                                     lambda msg, a=axis, nd=node: self._on_command(a, nd, msg), qos)
            self.controllers.append(node)
        self.joints = sorted([(n["hub_joint"], HUB), (n["reel_joint"], WINCH),
                              (n["swing_joint"], TETHER_ANGLE)])
        self.executor = SingleThreadedExecutor(context=self.context)
        for node in (self.broadcaster, self.cell, *self.controllers):
            self.executor.add_node(node)
        self.spinner = threading.Thread(target=self.executor.spin, name="standins", daemon=True)
        self.spinner.start()
        self.loop = ACTIVE
        self.cell_due = 0.0
        self.running = True
        self.thread = threading.Thread(target=self._update_loop, name="controller-manager",
                                       daemon=True)
        self.thread.start()

    # the controllers (JointGroup{Effort,Velocity}Controller: one joint each)
    def _on_command(self, axis: str, node, msg: Float64MultiArray) -> None:
        if len(msg.data) != 1:
            self.refused += 1
            node.get_logger().error(f"command size ({len(msg.data)}) does not match number of "
                                    "interfaces (1)", throttle_duration_sec=1.0)
            return
        if not math.isfinite(msg.data[0]):
            self.refused += 1
            node.get_logger().warn("command contains NaN or Inf values: dropped",
                                   throttle_duration_sec=1.0)
            return
        with self.lock:
            if self.silent:
                return
            if not self.moving:  # the stand lets go as of the last read: the step the
                self.release()  # loop left out then is taken now, under the zero commands
                self.step()
            self.commands[axis] = msg.data[0]

    def applied(self) -> tuple[float, float]:
        return self.commands[HUB], self.commands[WINCH] * self.rig.winch.drum_radius

    def drive_states(self) -> dict[str, str]:
        return {HUB: self.loop, WINCH: self.loop}

    def counters(self) -> dict:
        return {"refused_commands": self.refused}

    def fault(self, axis: str, code: int | None = None) -> None:
        raise ValueError("a rig on ros2_control reports no drive faults on these topics")

    def silence(self) -> None:
        """The controller manager hangs: nothing is read or published, no new command is
        written; the hardware goes on applying the last (the physics never stops)."""
        with self.lock:
            self.silent = True
            self.loop = STOPPED

    # the controller manager's loop
    def _joint_states(self) -> JointState:
        sc, radius = self.scale, self.rig.winch.drum_radius
        per_count = {HUB: sc.rad_per_hub_count, WINCH: sc.m_per_winch_count / radius,
                     TETHER_ANGLE: sc.rad_per_angle_count}
        tension = self.plant.measure().tension
        effort = {HUB: self.torque, WINCH: tension * radius, TETHER_ANGLE: math.nan}
        msg = JointState()
        msg.header.stamp = self.broadcaster.get_clock().now().to_msg()
        for joint, axis in self.joints:
            counts, velocity = self.encoder(axis)
            msg.name.append(joint)
            msg.position.append(counts * per_count[axis])
            msg.velocity.append(velocity * per_count[axis])
            msg.effort.append(effort[axis])
        return msg

    def _update_loop(self) -> None:
        due = time.monotonic()
        while self.running:
            due += self.dt
            time.sleep(max(0.0, due - time.monotonic()))
            with self.lock:
                if self.silent:
                    if self.moving:
                        self.step()
                    continue
                joints = self._joint_states()  # read
                tension = None
                now = time.monotonic()
                if now >= self.cell_due - 1e-4:
                    self.cell_due = max(self.cell_due + self.cell_period, now)
                    tension = self.tension()
                if self.moving:  # write, then the plant moves one period
                    self.step()
            try:
                self.joint_pub.publish(joints)
                if tension is not None:
                    msg = WrenchStamped()
                    msg.header.stamp = joints.header.stamp
                    setattr(msg.wrench.force, self.names["tension_axis"], tension)
                    self.tension_pub.publish(msg)
            except Exception:  # the context is shutting down
                return

    def close(self) -> None:
        self.running = False
        self.thread.join(timeout=1.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.spinner.join(timeout=1.0)
        for node in (self.broadcaster, self.cell, *self.controllers):
            node.destroy_node()
        rclpy.shutdown(context=self.context)
