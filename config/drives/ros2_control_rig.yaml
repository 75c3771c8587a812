# TEMPLATE: a rig that ros2_control already drives. Its controller manager runs a
# joint_state_broadcaster, a force_torque_sensor_broadcaster of the load cell, an
# effort_controllers/JointGroupEffortController of the hub joint and a
# velocity_controllers/JointGroupVelocityController of the reel joint, on the same
# ROS domain as `sling run --domain N`. Read "A rig on ros2_control" in
# msg_docs/drives.md first: its forward controllers keep the last command forever.
#   sling run --config config/lab_tabletop.yaml --mode hil --rig my_rig.yaml --domain N
backend: ros2_control
emulated: false
timing:
  heartbeat_timeout: 0.3            # s without joint states: the rig lost
  boot_timeout: 10.0                # s for the broadcasters and controllers to be found
  feedback_timeout: 0.015           # s for the next joint states: 1.5 updates of 10 ms
hub:
  counts_per_rev: 16384             # the hub encoder's resolution: the state's
  gear_ratio: 1.0
  rated_torque: 0.5
  max_torque: 800                   # per mille of rated x gear: the hub torque limit
  quick_stop: ramp
  quick_stop_decel: 2.0             # rad/s^2
winch:
  counts_per_rev: 4096
  gear_ratio: 10.0
  quick_stop: hold
  drum_radius: 0.01                 # m: the reel joint is the drum (rad at the drum)
tether_angle:
  drive: node
tension:
  drive: node
  sample_rate: 80.0
  noise: 0.0                        # N rms of one sample: YOUR cell's, measured at rest
ros2_control:
  joint_states_topic: /joint_states
  broadcaster: joint_state_broadcaster
  hub_joint: hub_joint              # YOUR URDF's joint names
  reel_joint: reel_joint
  swing_joint: tether_swing_joint
  hub_controller: hub_effort_controller
  winch_controller: winch_velocity_controller
  tension_topic: /tension_broadcaster/wrench
  tension_publisher: tension_broadcaster
  tension_axis: z
