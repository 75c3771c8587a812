"""The words of a mission, each defined once: phases, simulator and run modes,
supervisor modes, protection levels, trip actions and outcomes. Every module (core,
ROS glue, CLI) and every message that carries one of them uses these constants."""

# Mission phases, in order; `COMPLETE` holds the final rate and length after the last.
INITIAL_SPIN, DEPLOYMENT, FINAL_SPIN = "initial_spin", "deployment", "final_spin"
SETTLING = "settling"  # the damped law at constrained power: the torque ramped down
COMPLETE = "complete"
ABORTED = "aborted"  # after an abort: the safe hold, for good
WAITING = "waiting"  # the controller's phase before the mission is started
# index = the series' "phase" column
PHASES = (INITIAL_SPIN, DEPLOYMENT, FINAL_SPIN, SETTLING, COMPLETE)

# Scenarios of the paper's Table 1 and the deployment laws: the paper's constrained-power
# laws (Eq. 7 on the measured state, L(t) of Eq. 41) and the closed-loop damped one.
SCENARIOS = ("A", "B", "C", "D")
CONTROL_I_SCENARIOS = ("A", "B")  # deploy at a constant hub rate (C and D accelerate: Control II)
DEPLOY_MEASURED, DEPLOY_SCHEDULED, DEPLOY_DAMPED = "measured", "scheduled", "damped"
DEPLOY_LAWS = (DEPLOY_MEASURED, DEPLOY_SCHEDULED, DEPLOY_DAMPED)
# A torque-limited spin-up of the retracted payload: docked at the hub's rim (the sling
# a rigid body until the reel pays out), or free on its short tether.
SPIN_DOCKED, SPIN_FREE = "docked", "free"
SPIN_UPS = (SPIN_DOCKED, SPIN_FREE)

# How the plant is run: the simulator in lockstep or realtime, or motor drivers: others'
# (drivers) or sling_drive_node on a rig file's drives, emulated or real (hil), which
# the other nodes see as drivers mode.
LOCKSTEP, REALTIME, DRIVERS, HIL = "lockstep", "realtime", "drivers", "hil"
SIM_MODES = (LOCKSTEP, REALTIME)
LOOP_MODES = (LOCKSTEP, REALTIME, DRIVERS)  # the nodes' `mode` parameter
RUN_MODES = LOOP_MODES + (HIL,)  # `sling run --mode`
DRIVER_MODES = (DRIVERS, HIL)


def loop_mode(run_mode: str) -> str:
    """The mode the nodes run in for a `sling run --mode`."""
    return DRIVERS if run_mode == HIL else run_mode

# The supervisor's command to the controller.
MODE_RUN, MODE_HOLD, MODE_ABORT = "run", "hold", "abort"
TRIP_ACTIONS = (MODE_HOLD, MODE_ABORT)

# Tension protection levels (latched trip).
PROTECTION_OK, PROTECTION_WARN, PROTECTION_TRIP = "ok", "warn", "trip"

# Outcomes of a mission (core.safety.outcome): complete, degraded (the end state reached
# with violations), tripped, aborted, failed (a node or the plant lost).
OUTCOME_COMPLETE, OUTCOME_TRIPPED, OUTCOME_ABORTED = COMPLETE, "tripped", ABORTED
OUTCOME_DEGRADED, OUTCOME_FAILED = "degraded", "failed"
OUTCOMES = (OUTCOME_COMPLETE, OUTCOME_DEGRADED, OUTCOME_TRIPPED, OUTCOME_ABORTED, OUTCOME_FAILED)
