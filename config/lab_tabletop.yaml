# A tabletop sling: a 50 g payload on a 1 m line from a 10 cm hub, spun to 6 rad/s
# (payload speed 6.6 m/s). Scenario B: deploy at 3 rad/s with the angle ramped
# down from half the length (beta), then spin up at the Eq. 18 bound.
#
# The motor and reel are ideal here on purpose: from rest, a torque-limited
# spin-up swings a 5 mm tether over the top of the hub, and a reel accelerating
# faster than the line's tension allows (here ~0.04 m/s^2 at the start) would
# slacken it; the rigid-tether model carries neither case faithfully.
scenario: B
payload_mass: 0.05          # kg
hub_radius: 0.1             # m
hub_inertia: 0.002          # kg m^2
final_length: 1.0           # m
final_rate: 6.0             # rad/s
deploy_start_rate: 3.0      # rad/s
control_period: 0.01        # s (100 Hz)
power_limit: .inf           # W
winch_rate_limit: 0.5       # m/s
deploy_angle: 1.5707963267948966   # rad
beta: 0.5
initial_length: 0.005       # m
