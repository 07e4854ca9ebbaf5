"""The plant connection: OPC UA client, tag map, quality and the virtual DCS (asyncua,
no rclpy). The ROS side is :mod:`chem_apc.ros.opcua_gateway_node`."""
