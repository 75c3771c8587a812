# The tabletop sling (config/lab_tabletop.yaml) on two emulated CiA-402 drives:
# `sling run --config config/lab_tabletop.yaml --mode hil --rig config/drives/cia402_emulated.yaml`.
# The emulator (`sling emulate`) serves the bus on 127.0.0.1 (python-can-remote);
# its drives are backed by the core's plant, with the imperfections below.
backend: cia402
emulated: true
eds: sling_cia402.eds
bus:
  interface: remote                 # python-can-remote, loopback only
  channel: ws://127.0.0.1:54701/
  bitrate: 1000000
  master_node_id: 127
timing:
  heartbeat_period: 0.05            # s, the driver's heartbeat
  heartbeat_timeout: 0.5            # s, each side's consumer (0.3 s was seen missed by a
                                    # driver starved at start-up on a shared machine)
  boot_timeout: 5.0
  sdo_timeout: 1.0
  state_timeout: 2.0                # s per CiA-402 transition (generous: shared CI machines)
  feedback_timeout: 0.008           # s after SYNC for every TPDO (of a 10 ms cycle)
  lost_after_missed: 10             # cycles: an emulator on a shared machine is starved at
                                    # times (30 ms seen); real drives keep the default 3
hub:                                # direct drive, torque mode (CST)
  node_id: 1
  gear_ratio: 1.0
  counts_per_rev: 16384             # 14-bit encoder
  rated_torque: 0.5                 # N m; torque in steps of 0.5 mN m
  max_torque: 1000                  # per mille
  quick_stop: ramp
  quick_stop_decel: 2.0             # rad/s^2 at the hub
winch:                              # geared reel, velocity mode (CSV)
  node_id: 2
  gear_ratio: 10.0
  counts_per_rev: 4096
  rated_torque: 0.1
  max_torque: 1000
  quick_stop: hold                  # stays in QUICK STOP ACTIVE at rate 0 (brake)
  drum_radius: 0.01                 # m
tether_angle:                       # an encoder on the hub drive's auxiliary input
  drive: hub
  counts_per_rev: 4096
tension:                            # the load cell on the winch drive's analog input
  drive: winch
  newtons_per_count: 1.0e-5
  sample_rate: 80.0                 # Hz: an HX711-class cell, slower than the 100 Hz loop
  noise: 0.0003                     # N rms of one sample: the emulated cell's, below
emulation:
  load_cell_noise: 0.0003           # N rms (1/4000 of a 5 N cell peak to peak, about)
  load_cell_bias: 0.0
  transport_delay: 0.0
  seed: 1
