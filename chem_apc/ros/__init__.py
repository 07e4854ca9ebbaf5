"""The only subpackage that imports rclpy or ROS message packages: nodes, message
conversion, QoS, parameter declaration, recording and the scenario runner."""
