"""Identification of the robot from its own logs (no rclpy): see identification.py."""
