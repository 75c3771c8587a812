# The tabletop sling of lab_tabletop.yaml on ideal actuators, as the paper's: a 50 g
# payload on a 1 m line from a 10 cm hub, spun to 6 rad/s. Scenario B: deploy at
# 3 rad/s with the angle ramped down from half the length (beta), then spin up at
# the Eq. 18 bound. The stack's process tests run it: it is short and exactly
# repeatable. At 90 deg the 5 mm line starts tangent to the rim, where a start that
# lags the schedule (a refused first command, once) swings it past 91 deg onto the
# hub; the rig's mission deploys at 1 rad.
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
