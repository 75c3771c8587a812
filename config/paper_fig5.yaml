# Fig. 5: scenario A at P = 5 kW; the winch runs Eq. 7 on the measured hub rate
# and tether angle, the hub motor delivers P / theta_dot.
scenario: A
payload_mass: 1000.0        # kg
hub_radius: 500.0           # m
hub_inertia: 2.5e8          # kg m^2 (= m r^2; see ERRATA.md)
final_length: 20000.0       # m
final_rate: 0.05            # rad/s
control_period: 5.0         # s
power_limit: 5000.0         # W
deploy_law: measured
initial_length: 1.0         # m
