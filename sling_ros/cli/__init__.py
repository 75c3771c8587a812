"""The `sling` command line: plan, simulate (offline), and the ROS stack's run and report."""
