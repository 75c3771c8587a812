# Fig. 4: scenario A, unlimited power, modified angle profile with beta = 0.6 (Eqs. 30-33).
scenario: A
payload_mass: 1000.0        # kg
hub_radius: 500.0           # m
hub_inertia: 2.5e8          # kg m^2 (= m r^2; see ERRATA.md)
final_length: 20000.0       # m
final_rate: 0.05            # rad/s -> payload speed 1025 m/s
control_period: 1.0         # s
power_limit: .inf           # unlimited power: prescribed hub motion
deploy_angle: 1.5707963267948966   # rad (90 deg)
beta: 0.6
initial_length: 1.0         # m (L = 0 is singular)
