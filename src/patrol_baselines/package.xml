<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>patrol_baselines</name>
  <version>0.1.0</version>
  <description>Classic multi-robot patrol strategies (random, greedy, CBLS, cyclic, softmax) as patrol policy plugins.</description>
  <maintainer email="patrol@example.org">patrol developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>patrol_sim</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-networkx</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
