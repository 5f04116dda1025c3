<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>risouav_planner</name>
  <version>0.1.0</version>
  <description>RISoUAV scenarios, LoS world, channel, energy, Stage 1 tube planner and Stage 2 receding horizon (core and nodes).</description>
  <maintainer email="team@risouav.dev">RISoUAV team</maintainer>
  <license>Apache-2.0</license>

  <!-- the nodes and risouav_planner.ros -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>risouav_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <!-- the core: arrays, scenario files, the LoS world (fcl: pip python-fcl; trimesh reads
       meshes and uses rtree and scipy for its queries), the figures -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-shapely</exec_depend>
  <exec_depend>python3-fcl</exec_depend>
  <exec_depend>python3-trimesh</exec_depend>
  <exec_depend>python3-rtree</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-osmium</exec_depend>
  <exec_depend>python3-networkx</exec_depend>
  <exec_depend>python3-pyproj</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
