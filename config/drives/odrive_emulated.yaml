# The tabletop sling (config/lab_tabletop.yaml) on two emulated ODrive axes
# (CANSimple, firmware 0.6), a tether-angle encoder on an ODrive node of its own
# and a load cell on a CAN node of its own:
# `sling run --config config/lab_tabletop.yaml --mode hil --rig config/drives/odrive_emulated.yaml`.
# The emulator (`sling emulate`) serves the bus on 127.0.0.1 (python-can-remote).
backend: odrive
emulated: true
bus:
  interface: remote                 # python-can-remote, loopback only
  channel: ws://127.0.0.1:54702/
  bitrate: 1000000
timing:
  heartbeat_period: 0.05            # s, each node's heartbeat (set over RxSdo)
  heartbeat_timeout: 0.5            # s: the axes' watchdog, fed by each cycle's setpoints
                                    # (above the drive node's 0.25 s cycle before the mission)
  boot_timeout: 5.0                 # s for each node's first heartbeat
  sdo_timeout: 1.0
  state_timeout: 2.0                # s per axis-state change (generous: shared CI machines)
  feedback_timeout: 0.015           # s for every node's next estimate: 1.5 periods of 10 ms
  lost_after_missed: 10             # cycles: an emulator on a shared machine is starved at
                                    # times (30 ms seen); real drives keep the default 3
hub:                                # direct drive, torque control
  node_id: 1
  gear_ratio: 1.0
  counts_per_rev: 16384             # 14-bit encoder
  rated_torque: 0.5                 # N m at the motor
  max_torque: 1000                  # per mille of rated: the driver's torque limit
  quick_stop: ramp                  # the driver ramps a velocity setpoint down
  quick_stop_decel: 2.0             # rad/s^2 at the hub
winch:                              # geared reel, velocity control
  node_id: 2
  gear_ratio: 10.0
  counts_per_rev: 4096
  rated_torque: 0.1
  max_torque: 1000
  quick_stop: hold                  # velocity setpoint 0
  brake_gpio: 3                     # the brake, engaged whenever the axis is idle
  drum_radius: 0.01                 # m
tether_angle:                       # an ODrive node with only the encoder, left idle
  drive: node
  node_id: 3
  counts_per_rev: 4096
tension:                            # an HX711-class cell on a microcontroller with CAN
  drive: node
  can_id: 0x300                     # INT32 counts, little-endian, each sample
  newtons_per_count: 1.0e-5
  sample_rate: 80.0                 # Hz: slower than the 100 Hz loop
  noise: 0.0003                     # N rms of one sample: the emulated cell's, below
odrive:                             # from flat_endpoints.json of firmware 0.6.10 (hw 6.2.0)
  firmware: 0.6.10
  enable_watchdog: 201              # axis0.config.enable_watchdog
  watchdog_timeout: 200             # axis0.config.watchdog_timeout
  heartbeat_msg_rate_ms: 231        # axis0.config.can.heartbeat_msg_rate_ms
  encoder_msg_rate_ms: 232          # axis0.config.can.encoder_msg_rate_ms
  brake_gpio_num: 437               # axis0.mechanical_brake.config.gpio_num
  control_mode: 382                 # axis0.controller.config.control_mode
  input_mode: 383                   # axis0.controller.config.input_mode
emulation:
  load_cell_noise: 0.0003           # N rms
  load_cell_bias: 0.0
  transport_delay: 0.0
  seed: 1
