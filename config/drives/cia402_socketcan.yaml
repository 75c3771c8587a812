# TEMPLATE: a real tabletop rig on two CiA-402 servo drives over socketcan.
# Copy it, fill in YOUR drives' values from their manuals, and read the safety
# checklist in msg_docs/drives.md before the first power-on (tether off).
#   sudo ip link set can0 up type can bitrate 1000000
#   sling run --config config/lab_tabletop.yaml --mode hil --rig my_rig.yaml
backend: cia402
emulated: false
eds: sling_cia402.eds               # your drive vendor's EDS file, beside this one
bus:
  interface: socketcan
  channel: can0
  bitrate: 1000000
  master_node_id: 127               # the driver's heartbeat: COB-ID 0x77F
timing:
  heartbeat_period: 0.05            # s
  heartbeat_timeout: 0.3            # s: drives quick-stop this long after the driver's last heartbeat
  boot_timeout: 5.0
  sdo_timeout: 0.5
  state_timeout: 1.0
  feedback_timeout: 0.005           # s after SYNC for every TPDO (of a 10 ms cycle)
hub:
  node_id: 1
  gear_ratio: 1.0                   # motor revolutions per hub revolution
  counts_per_rev: 16384             # the motor encoder, in the drive's position units
  rated_torque: 0.5                 # N m (0x6076): torque objects are per mille of it
  max_torque: 800                   # per mille: below the motor's peak
  quick_stop: ramp
  quick_stop_decel: 2.0             # rad/s^2 at the hub
  vendor_id: null                   # 0x1018:1 of your drive: fill in to check the wiring
  product_code: null
winch:
  node_id: 2
  gear_ratio: 10.0
  counts_per_rev: 4096
  rated_torque: 0.1
  max_torque: 1000
  quick_stop: hold                  # the drive holds (brake): never coast under tension
  drum_radius: 0.01                 # m
  vendor_id: null
  product_code: null
tether_angle:                       # an encoder on an auxiliary input of the hub drive
  drive: hub
  counts_per_rev: 4096
  position_object: 0x2100           # where YOUR drive maps its second encoder (manual)
  velocity_object: 0x2101
tension:                            # a bridge amplifier into the winch drive's analog input
  drive: winch
  newtons_per_count: 1.0e-5         # from the cell's calibration
  sample_rate: 1000.0
  noise: 0.0                        # N rms of one sample: YOUR cell's, measured at rest
  object: 0x2110                    # YOUR drive's analog input object
