# Fig. 6: scenario B at P = 5 kW: deploy at 0.025 rad/s with L(t) of corrected
# Eq. 41 (Table 3), then spin up at constant power with L = L_f.
scenario: B
payload_mass: 1000.0        # kg
hub_radius: 500.0           # m
hub_inertia: 2.5e8          # kg m^2 (= m r^2; see ERRATA.md)
final_length: 20000.0       # m
final_rate: 0.05            # rad/s
deploy_start_rate: 0.025    # rad/s
control_period: 5.0         # s
power_limit: 5000.0         # W
deploy_law: scheduled
initial_length: 1.0         # m
