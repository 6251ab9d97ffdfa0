<?xml version="1.0"?>
<!--
  mobile_manipulator: a simulated analogue of a mobile manipulator, for invcal's studies.

  Made-up, plausible numbers (not any real robot's file): a differential-drive
  base (base_footprint -> base_link, two wheels, a laser), a torso lifted by a
  prismatic joint (0-350 mm along z), a pan-tilt head with a camera, and a
  7-joint arm (shoulder yaw, shoulder pitch, upper-arm roll, elbow, forearm
  roll, wrist pitch, wrist roll) whose joint frames are set by rpy origins so
  that every axis is z in its own frame, as typical URDFs do; arm_7_link
  carries a tool link and a gripper (fixed).

  The link tree has several leaves (wheels, laser, camera, gripper): the arm
  chain is  chain_from_urdf(path, tip_link="arm_7_link") (on the command line, the tip-link option).
  URDF units: metres, radians.
-->
<robot name="mobile_manipulator">
  <link name="base_footprint"/>
  <link name="base_link"/>
  <link name="wheel_left_link"/>
  <link name="wheel_right_link"/>
  <link name="base_laser_link"/>
  <link name="torso_fixed_link"/>
  <link name="torso_lift_link"/>
  <link name="head_1_link"/>
  <link name="head_2_link"/>
  <link name="head_camera_link"/>
  <link name="arm_1_link"/>
  <link name="arm_2_link"/>
  <link name="arm_3_link"/>
  <link name="arm_4_link"/>
  <link name="arm_5_link"/>
  <link name="arm_6_link"/>
  <link name="arm_7_link"/>
  <link name="arm_tool_link"/>
  <link name="gripper_link"/>

  <!-- the mobile base -->
  <joint name="base_footprint_joint" type="fixed">
    <parent link="base_footprint"/><child link="base_link"/>
    <origin xyz="0 0 0.095" rpy="0 0 0"/>
  </joint>
  <joint name="wheel_left_joint" type="continuous">
    <parent link="base_link"/><child link="wheel_left_link"/>
    <origin xyz="0 0.21 -0.02" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="8" velocity="10"/>
  </joint>
  <joint name="wheel_right_joint" type="continuous">
    <parent link="base_link"/><child link="wheel_right_link"/>
    <origin xyz="0 -0.21 -0.02" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="8" velocity="10"/>
  </joint>
  <joint name="base_laser_joint" type="fixed">
    <parent link="base_link"/><child link="base_laser_link"/>
    <origin xyz="0.23 0 0.04" rpy="0 0 0"/>
  </joint>

  <!-- the torso: a fixed column and the lift -->
  <joint name="torso_fixed_joint" type="fixed">
    <parent link="base_link"/><child link="torso_fixed_link"/>
    <origin xyz="-0.055 0 0.18" rpy="0 0 0"/>
  </joint>
  <joint name="torso_lift_joint" type="prismatic">
    <parent link="torso_fixed_link"/><child link="torso_lift_link"/>
    <origin xyz="0 0 0.57" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.0" upper="0.35" effort="1800" velocity="0.06"/>
  </joint>

  <!-- the head: pan, tilt, a camera -->
  <joint name="head_1_joint" type="revolute">
    <parent link="torso_lift_link"/><child link="head_1_link"/>
    <origin xyz="0.175 0 0.205" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.3" upper="1.3" effort="5" velocity="3"/>
  </joint>
  <joint name="head_2_joint" type="revolute">
    <parent link="head_1_link"/><child link="head_2_link"/>
    <origin xyz="0.006 0 0.095" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.0" upper="0.8" effort="5" velocity="3"/>
  </joint>
  <joint name="head_camera_joint" type="fixed">
    <parent link="head_2_link"/><child link="head_camera_link"/>
    <origin xyz="0.065 0.11 0.0" rpy="-1.5707963267948966 0 0"/>
  </joint>

  <!-- the arm -->
  <joint name="arm_1_joint" type="revolute">
    <parent link="torso_lift_link"/><child link="arm_1_link"/>
    <origin xyz="0.148 0.022 -0.138" rpy="0 0 -1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.2" upper="2.65" effort="40" velocity="2.2"/>
  </joint>
  <joint name="arm_2_joint" type="revolute">
    <parent link="arm_1_link"/><child link="arm_2_link"/>
    <origin xyz="0.118 0.012 -0.036" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.45" upper="1.05" effort="40" velocity="2.2"/>
  </joint>
  <joint name="arm_3_joint" type="revolute">
    <parent link="arm_2_link"/><child link="arm_3_link"/>
    <origin xyz="0.094 0.0 0.008" rpy="0 1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.3" upper="1.4" effort="25" velocity="2.5"/>
  </joint>
  <joint name="arm_4_joint" type="revolute">
    <parent link="arm_3_link"/><child link="arm_4_link"/>
    <origin xyz="-0.018 0.012 0.213" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.3" upper="2.3" effort="25" velocity="2.5"/>
  </joint>
  <joint name="arm_5_joint" type="revolute">
    <parent link="arm_4_link"/><child link="arm_5_link"/>
    <origin xyz="0.016 0.158 0.0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.05" upper="2.05" effort="6" velocity="2.9"/>
  </joint>
  <joint name="arm_6_joint" type="revolute">
    <parent link="arm_5_link"/><child link="arm_6_link"/>
    <origin xyz="0.0 -0.009 0.154" rpy="0 -1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.39" upper="1.39" effort="6" velocity="2.9"/>
  </joint>
  <joint name="arm_7_joint" type="revolute">
    <parent link="arm_6_link"/><child link="arm_7_link"/>
    <origin xyz="0.057 0.0 0.0" rpy="0 1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.05" upper="2.05" effort="6" velocity="2.9"/>
  </joint>
  <joint name="arm_tool_joint" type="fixed">
    <parent link="arm_7_link"/><child link="arm_tool_link"/>
    <origin xyz="0 0 0.046" rpy="0 0 1.5707963267948966"/>
  </joint>
  <joint name="gripper_joint" type="fixed">
    <parent link="arm_tool_link"/><child link="gripper_link"/>
    <origin xyz="0 0 0.012" rpy="0 0 0"/>
  </joint>
</robot>
