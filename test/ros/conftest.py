"""Fixtures of the ROS tests (the harness itself is in rosharness.py)."""

from rosharness import launch, probe  # noqa: F401
