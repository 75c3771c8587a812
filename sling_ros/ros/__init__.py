"""ROS glue shared by the nodes: names, QoS, conversions, parameters, the runner."""
