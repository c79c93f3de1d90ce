<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hev_bringup</name>
  <version>0.1.0</version>
  <description>Bring-up of the HEV node graph: start recorder, planner (or ECMS) and plant as processes for one route, wait for its end, stop them, summarise the bag; the comparison of the planner's models with hev-compare.</description>
  <maintainer email="hev-dev@example.org">HEV two-PG DP team</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>hev_msgs_py</exec_depend>
  <exec_depend>hev_sim_node</exec_depend>
  <exec_depend>hev_dp_planner</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
