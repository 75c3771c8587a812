# The tabletop sling (config/lab_tabletop.yaml) on a rig that ros2_control drives:
# `sling run --config config/lab_tabletop.yaml --mode hil --rig config/drives/ros2_control_emulated.yaml`.
# The emulator (`sling emulate`) stands in for the controller manager's
# joint_state_broadcaster, a force_torque_sensor_broadcaster of the load cell and
# two forward command controllers, on the run's ROS domain, backed by the core's plant.
backend: ros2_control
emulated: true
timing:
  heartbeat_timeout: 0.3            # s without joint states: the rig lost
  boot_timeout: 10.0                # s for the broadcasters and both controllers (discovery)
  feedback_timeout: 0.015           # s for the next joint states: 1.5 updates of 10 ms
  lost_after_missed: 10             # cycles: an emulator on a shared machine is starved at
                                    # times (30 ms seen); real drives keep the default 3
hub:
  gear_ratio: 1.0
  counts_per_rev: 16384             # the encoder behind the hub joint: the state's resolution
  rated_torque: 0.5                 # N m at the motor
  max_torque: 1000                  # per mille of rated: the driver's torque limit
  quick_stop: ramp                  # the driver ramps the rate down with torque
  quick_stop_decel: 2.0             # rad/s^2
winch:
  gear_ratio: 10.0
  counts_per_rev: 4096
  quick_stop: hold                  # velocity 0
  drum_radius: 0.01                 # m: the reel joint is the drum
tether_angle:
  drive: node                       # the swing joint of the joint states
  counts_per_rev: 4096
tension:
  drive: node                       # the WrenchStamped of the load cell
  sample_rate: 80.0
  noise: 0.0003                     # N rms of one sample: the emulated cell's, below
ros2_control:
  joint_states_topic: /joint_states
  broadcaster: joint_state_broadcaster
  hub_joint: hub_joint
  reel_joint: reel_joint
  swing_joint: tether_swing_joint
  hub_controller: hub_effort_controller         # effort_controllers/JointGroupEffortController
  winch_controller: winch_velocity_controller   # velocity_controllers/JointGroupVelocityController
  tension_topic: /tension_broadcaster/wrench
  tension_publisher: tension_broadcaster
  tension_axis: z
emulation:
  load_cell_noise: 0.0003
  seed: 1
