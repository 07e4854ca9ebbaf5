"""chem_apc: RTO and advanced process control for chemical plants on ROS 2 Jazzy.

Everything outside ``chem_apc.ros`` is plain Python (numpy, CasADi, OSQP) and imports
without rclpy.
"""

__version__ = "0.1.0"
