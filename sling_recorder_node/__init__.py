"""sling_recorder_node: every topic of the contract into a crash-safe rosbag2 bag."""
