"""Shared, rclpy-free pieces of heli-sil: model parameters and the signal records that cross nodes.

Everything here is plain Python/numpy. ROS-specific helpers live in :mod:`heli_common.ros` and are only
imported by node modules.
"""
