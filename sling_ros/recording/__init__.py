"""Bags: writing the crash-safe split rosbag2 bag (`bag`) and reading a recorded
run back (`reader`). rosbags, no rclpy."""
