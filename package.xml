<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>trussbot_ros</name>
  <version>0.1.0</version>
  <description>TrussBot: stiffness model, simulator and ROS 2 nodes for a compliant truss robot of
    tetrahedral modules driven by tendons (trussbot_core library + trussbot_ros nodes).</description>
  <maintainer email="dev@trussbot.invalid">trussbot developers</maintainer>
  <license>BSD-3-Clause</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>trussbot_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-pil</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- coal (GJK distances) is released for Jazzy as the ROS package "coal". trimesh, rosbags
       and threadpoolctl have no rosdep keys: `pip install trimesh rosbags threadpoolctl`
       (they are declared in setup.py; scripts/setup.sh installs everything from PyPI). -->
  <exec_depend>coal</exec_depend>
  <!-- numba (trussbot_core/compiled.py: the simulation step's compiled loops) and its compiler
       llvmlite (trussbot_core/lapack.py: scipy's LAPACK for those loops): Ubuntu 24.04 packages
       python3-numba, but no rosdep key for it was confirmed, so they are pip dependencies
       here: `pip install numba` brings both (declared in setup.py). -->
  <!-- viser (`trussbot view`, the browser 3D viewer; its web client ships in the wheel) is
       pip-only: `pip install viser` (declared in setup.py). -->

  <!-- trussbot optimize: cma (CMA-ES), dask and distributed (the cluster that runs the
       evaluations). Ubuntu 24.04 packages python3-dask and python3-distributed (2023.12); no
       rosdep key for them or for cma was confirmed, so they are pip dependencies here:
       `pip install cma dask distributed` (declared in setup.py; scripts/setup.sh pins them). -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>ament_copyright</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
