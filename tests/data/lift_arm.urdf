<?xml version="1.0"?>
<!-- Test fixture for invcal.model.urdf_import: a lift (prismatic) carrying a torso
     with a head (side branch) and a 7-joint arm (j4 continuous) with a camera on
     link1 (another side branch). Leaves: head, camera, tool0. Metres, radians. -->
<robot name="lift_arm">
  <link name="world"/>
  <link name="base_link"/>
  <link name="slider"/>
  <link name="torso"/>
  <link name="head"/>
  <link name="link1"/>
  <link name="camera"/>
  <link name="link2"/>
  <link name="link2b"/>
  <link name="link3"/>
  <link name="link4"/>
  <link name="link5"/>
  <link name="link6"/>
  <link name="link7"/>
  <link name="flange"/>
  <link name="tool0"/>

  <!-- fixed joint at the very start of the chain -->
  <joint name="world_to_base" type="fixed">
    <parent link="world"/><child link="base_link"/>
    <origin xyz="0.5 -0.25 0.05" rpy="0.02 -0.03 0.7"/>
  </joint>
  <joint name="lift" type="prismatic">
    <parent link="base_link"/><child link="slider"/>
    <origin xyz="0.1 0.0 0.3" rpy="0 0 0.1"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.2" upper="0.35" effort="100" velocity="0.5"/>
  </joint>
  <joint name="torso_mount" type="fixed">
    <parent link="slider"/><child link="torso"/>
    <origin xyz="0.0 0.05 0.2" rpy="0.1 0 0"/>
  </joint>
  <!-- side branch: the head -->
  <joint name="head_pan" type="revolute">
    <parent link="torso"/><child link="head"/>
    <origin xyz="0 0 0.4" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5" upper="1.5" effort="10" velocity="1"/>
  </joint>
  <joint name="j1" type="revolute">
    <parent link="torso"/><child link="link1"/>
    <origin xyz="0.12 -0.2 0.25" rpy="1.5707963267948966 0 -0.3"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" effort="50" velocity="2"/>
  </joint>
  <!-- side branch: a camera on link1 -->
  <joint name="camera_mount" type="fixed">
    <parent link="link1"/><child link="camera"/>
    <origin xyz="0.03 0.02 0.01" rpy="0 0.5 0"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0.11" rpy="0.2 0.1 -0.05"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.8" upper="1.9" effort="50" velocity="2"/>
  </joint>
  <joint name="link2_extension" type="fixed">
    <parent link="link2"/><child link="link2b"/>
    <origin xyz="0.02 0.0 0.3" rpy="0 -0.25 0"/>
  </joint>
  <joint name="j3" type="revolute">
    <parent link="link2b"/><child link="link3"/>
    <origin xyz="0 0.01 0.05" rpy="-0.4 0 0.2"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.5" upper="2.0" effort="30" velocity="2"/>
  </joint>
  <joint name="j4" type="continuous">
    <parent link="link3"/><child link="link4"/>
    <origin xyz="0.28 0 0.02" rpy="0 0.3 0"/>
    <axis xyz="0 0.6 0.8"/>
  </joint>
  <joint name="j5" type="revolute">
    <parent link="link4"/><child link="link5"/>
    <origin xyz="0.0 0.0 0.09" rpy="0.05 1.1 -0.7"/>
    <axis xyz="0.48 -0.6 0.64"/>
    <limit lower="-2.0" upper="2.0" effort="20" velocity="3"/>
  </joint>
  <joint name="j6" type="revolute">
    <parent link="link5"/><child link="link6"/>
    <origin xyz="0.07 -0.03 0.0" rpy="0 0 1.2"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-3.0" upper="3.0" effort="10" velocity="3"/>
  </joint>
  <joint name="j7" type="revolute">
    <parent link="link6"/><child link="link7"/>
    <origin xyz="0 0.06 0.04" rpy="-0.6 0.2 0.3"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.1" upper="3.1" effort="10" velocity="4"/>
  </joint>
  <!-- two fixed joints after the last moving joint -->
  <joint name="flange_mount" type="fixed">
    <parent link="link7"/><child link="flange"/>
    <origin xyz="0 0 0.045" rpy="0 0 0.785"/>
  </joint>
  <joint name="tool_mount" type="fixed">
    <parent link="flange"/><child link="tool0"/>
    <origin xyz="0.01 0.0 0.12" rpy="3.14159 0 0"/>
  </joint>
</robot>
