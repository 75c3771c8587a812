# A tabletop sling: a 50 g payload on a 1 m line from a 10 cm hub, spun to 6 rad/s
# (payload speed 6.6 m/s). Scenario B: deploy at 3 rad/s at a constant 1 rad, then
# spin up at the Eq. 18 bound.
#
# The actuators are a small rig's: the hub on a gimbal-class BLDC motor whose FOC
# driver holds 0.05 N m continuous, and the line on a 1 cm spool whose servo reaches
# 0.5 m/s at 50 rad/s^2 (0.5 m/s^2 of line). The payload is docked at the hub's rim
# for the torque-limited spin-up (a rigid body, 0.15 s to 3 rad/s) and leaves the
# dock at the first reel-out, radially (phi = 0), where the line pulls it at
# w^2 (r + L) = 0.95 m/s^2: a reel faster than that would slacken it, and a
# deployment at 90 deg from there swings the line onto the hub (both stop a run).
#
# The hub's torque observer is on: a rig's model is never exact, and an error the
# rate loop alone leaves (an angle encoder zeroed within its 1.5 mrad count misjudges
# the tether's pull on the hub by up to 0.3 mN m) holds the hub short of a final rate
# it then never reaches. lab_ideal.yaml is the same sling on ideal actuators.
scenario: B
payload_mass: 0.05          # kg
hub_radius: 0.1             # m
hub_inertia: 0.002          # kg m^2
final_length: 1.0           # m
final_rate: 6.0             # rad/s
deploy_start_rate: 3.0      # rad/s
control_period: 0.01        # s (100 Hz)
power_limit: .inf           # W
torque_limit: 0.05          # N m
spin_up: docked
winch_rate_limit: 0.5       # m/s
winch_accel_limit: 0.5      # m/s^2
deploy_angle: 1.0           # rad
initial_length: 0.005       # m
torque_observer_gain: 0.25
