<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>chem_apc</name>
  <version>0.1.0</version>
  <description>Real-time optimisation and advanced process control (linear MPC on OSQP,
    nonlinear MPC on CasADi) for chemical plants, with a plant simulator node.</description>
  <maintainer email="chem-apc@example.org">chem_apc developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- Runtime dependencies without a rosdep key that resolves on every Jazzy platform,
       installed from PyPI with the pins of requirements.txt / constraints.txt (README,
       "On a full ROS 2 Jazzy install"): casadi (IPOPT bundled), osqp, daqp, rosbags, mcap,
       mcap-ros2-support, torch (CPU), gymnasium, rich, pymoo, and for training only
       stable-baselines3; ray only for studies on a cluster. -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- Test-only, from PyPI: clarabel (the tests' independent QP solver), do-mpc
       (benchmark peer), pytest-timeout. -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
