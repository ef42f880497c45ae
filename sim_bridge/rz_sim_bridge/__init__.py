"""rz_sim_bridge: an rclpy node that runs a gymnasium environment behind ROS 2 topics.

See sim_bridge/README.md for topics, parameters, modes and the summary line.
"""

__version__ = "0.1.0"
