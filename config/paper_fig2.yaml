# Fig. 2: scenario A, unlimited power, constant deployment angle of 90 deg.
# Run it with `sling simulate --config config/paper_fig2.yaml --extend 4400` to see
# the free libration (and its tension peak) after deployment ends at 1600 s.
scenario: A
payload_mass: 1000.0        # kg
hub_radius: 500.0           # m
hub_inertia: 2.5e8          # kg m^2 (= m r^2; see ERRATA.md)
final_length: 20000.0       # m
final_rate: 0.05            # rad/s -> payload speed 1025 m/s
control_period: 1.0         # s
power_limit: .inf           # unlimited power: prescribed hub motion
deploy_angle: 1.5707963267948966   # rad (90 deg)
beta: 0.0
initial_length: 1.0         # m (L = 0 is singular)
