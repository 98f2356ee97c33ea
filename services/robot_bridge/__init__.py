"""robot_bridge."""
