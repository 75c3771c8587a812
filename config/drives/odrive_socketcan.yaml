# TEMPLATE: a real tabletop rig on two ODrive axes (firmware 0.6, CANSimple) over
# socketcan, a third ODrive node reading the tether-angle encoder, and a load cell
# on a microcontroller with a CAN transceiver. Copy it, fill in YOUR rig's values,
# and read the safety checklist in msg_docs/drives.md before the first power-on
# (tether off).
#   sudo ip link set can0 up type can bitrate 1000000
#   sling run --config config/lab_tabletop.yaml --mode hil --rig my_rig.yaml
backend: odrive
emulated: false
bus:
  interface: socketcan
  channel: can0
  bitrate: 1000000                  # the ODrives' can.config.baud_rate
timing:
  heartbeat_period: 0.05            # s: each node's heartbeat, set over RxSdo
  heartbeat_timeout: 0.5            # s: the axes' watchdog (fed by each cycle's setpoints);
                                    # expired: the axis goes IDLE and COASTS (the winch brakes)
  boot_timeout: 5.0
  sdo_timeout: 0.5
  state_timeout: 1.0
  feedback_timeout: 0.015           # s for every node's next estimate: 1.5 periods of 10 ms
hub:
  node_id: 1                        # axis0.config.can.node_id (CANSimple: 1..63)
  gear_ratio: 1.0
  counts_per_rev: 16384             # the encoder's resolution: the state's, for phase ends
  rated_torque: 0.5                 # N m at the motor
  max_torque: 800                   # per mille of rated: the driver's torque limit
  quick_stop: ramp                  # the driver ramps a velocity setpoint down
  quick_stop_decel: 2.0             # rad/s^2 at the hub
winch:
  node_id: 2
  gear_ratio: 10.0
  counts_per_rev: 4096
  rated_torque: 0.1
  max_torque: 800
  quick_stop: hold
  brake_gpio: 3                     # REQUIRED: the GPIO wired to the brake (engaged when idle)
  drum_radius: 0.01                 # m
tether_angle:
  drive: node
  node_id: 3                        # an ODrive node with only the encoder, left IDLE
  counts_per_rev: 4096
tension:
  drive: node
  can_id: 0x300                     # your load cell's frames: INT32 counts, little-endian
  newtons_per_count: 1.0e-5         # from a calibration with known weights
  sample_rate: 80.0                 # Hz: the ADC's own rate
  noise: 0.0                        # N rms of one sample: YOUR cell's, measured at rest
odrive:                             # FROM flat_endpoints.json OF YOUR EXACT FIRMWARE RELEASE
  firmware: 0.6.10                  # as Get_Version reports it: the driver refuses another
  enable_watchdog: 201              # axis0.config.enable_watchdog
  watchdog_timeout: 200             # axis0.config.watchdog_timeout
  heartbeat_msg_rate_ms: 231        # axis0.config.can.heartbeat_msg_rate_ms
  encoder_msg_rate_ms: 232          # axis0.config.can.encoder_msg_rate_ms
  brake_gpio_num: 437               # axis0.mechanical_brake.config.gpio_num
  control_mode: 382                 # axis0.controller.config.control_mode
  input_mode: 383                   # axis0.controller.config.input_mode
