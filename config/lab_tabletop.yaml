# A tabletop sling: a 50 g payload on a 1 m line from a 10 cm hub, spun to 6 rad/s
# (payload speed 6.6 m/s) by a torque-limited hub motor and a rate- and
# acceleration-limited reel. Scenario B: deploy at 3 rad/s, then spin up.
scenario: B
payload_mass: 0.05          # kg
hub_radius: 0.1             # m
hub_inertia: 0.002          # kg m^2
final_length: 1.0           # m
final_rate: 6.0             # rad/s
deploy_start_rate: 3.0      # rad/s
control_period: 0.01        # s (100 Hz)
power_limit: .inf           # W (the motor is torque-limited, not power-limited)
torque_limit: 0.1           # N m
winch_rate_limit: 0.5       # m/s
winch_accel_limit: 5.0      # m/s^2
deploy_angle: 1.5707963267948966   # rad
beta: 0.5
initial_length: 0.005       # m
