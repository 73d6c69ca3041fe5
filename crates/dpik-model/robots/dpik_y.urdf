<?xml version="1.0"?>
<!-- dpik_y: the built-in modular robot of dpik. A trunk of three joint modules,
     a chest module with two child joints (the Y node), and two arms of six
     joint modules each, a hand on each arm behind a fixed joint. -->
<robot name="dpik_y">
  <link name="base_link"/>
  <link name="trunk_yaw_link"/>
  <joint name="trunk_yaw" type="revolute">
    <parent link="base_link"/>
    <child link="trunk_yaw_link"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" velocity="3.0" effort="50"/>
  </joint>
  <link name="trunk_pitch_link"/>
  <joint name="trunk_pitch" type="revolute">
    <parent link="trunk_yaw_link"/>
    <child link="trunk_pitch_link"/>
    <origin xyz="0 0 0.25" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.8" upper="2.8" velocity="3.0" effort="50"/>
  </joint>
  <link name="chest"/>
  <joint name="trunk_twist" type="revolute">
    <parent link="trunk_pitch_link"/>
    <child link="chest"/>
    <origin xyz="0 0 0.25" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" velocity="3.0" effort="50"/>
  </joint>
  <link name="left_shoulder_mount"/>
  <joint name="left_shoulder_mount_joint" type="fixed">
    <parent link="chest"/>
    <child link="left_shoulder_mount"/>
    <origin xyz="0 0.2 0.3" rpy="-1.5708 0 0"/>
  </joint>
  <link name="left_shoulder_pitch_link"/>
  <joint name="left_shoulder_pitch" type="revolute">
    <parent link="left_shoulder_mount"/>
    <child link="left_shoulder_pitch_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.8" upper="2.8" velocity="3.0" effort="50"/>
  </joint>
  <link name="left_shoulder_roll_link"/>
  <joint name="left_shoulder_roll" type="revolute">
    <parent link="left_shoulder_pitch_link"/>
    <child link="left_shoulder_roll_link"/>
    <origin xyz="0 0 0.06" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2.8" upper="2.8" velocity="3.0" effort="50"/>
  </joint>
  <link name="left_upper_arm_yaw_link"/>
  <joint name="left_upper_arm_yaw" type="revolute">
    <parent link="left_shoulder_roll_link"/>
    <child link="left_upper_arm_yaw_link"/>
    <origin xyz="0 0 0.12" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" velocity="3.0" effort="50"/>
  </joint>
  <link name="left_elbow_link"/>
  <joint name="left_elbow" type="revolute">
    <parent link="left_upper_arm_yaw_link"/>
    <child link="left_elbow_link"/>
    <origin xyz="0 0 0.18" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.8" upper="2.8" velocity="3.0" effort="50"/>
  </joint>
  <link name="left_wrist_yaw_link"/>
  <joint name="left_wrist_yaw" type="revolute">
    <parent link="left_elbow_link"/>
    <child link="left_wrist_yaw_link"/>
    <origin xyz="0 0 0.13" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" velocity="3.0" effort="50"/>
  </joint>
  <link name="left_wrist_pitch_link"/>
  <joint name="left_wrist_pitch" type="revolute">
    <parent link="left_wrist_yaw_link"/>
    <child link="left_wrist_pitch_link"/>
    <origin xyz="0 0 0.12" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.8" upper="2.8" velocity="3.0" effort="50"/>
  </joint>
  <link name="left_hand"/>
  <joint name="left_hand_joint" type="fixed">
    <parent link="left_wrist_pitch_link"/>
    <child link="left_hand"/>
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
  </joint>
  <link name="right_shoulder_mount"/>
  <joint name="right_shoulder_mount_joint" type="fixed">
    <parent link="chest"/>
    <child link="right_shoulder_mount"/>
    <origin xyz="0 -0.2 0.3" rpy="1.5708 0 0"/>
  </joint>
  <link name="right_shoulder_pitch_link"/>
  <joint name="right_shoulder_pitch" type="revolute">
    <parent link="right_shoulder_mount"/>
    <child link="right_shoulder_pitch_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.8" upper="2.8" velocity="3.0" effort="50"/>
  </joint>
  <link name="right_shoulder_roll_link"/>
  <joint name="right_shoulder_roll" type="revolute">
    <parent link="right_shoulder_pitch_link"/>
    <child link="right_shoulder_roll_link"/>
    <origin xyz="0 0 0.06" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2.8" upper="2.8" velocity="3.0" effort="50"/>
  </joint>
  <link name="right_upper_arm_yaw_link"/>
  <joint name="right_upper_arm_yaw" type="revolute">
    <parent link="right_shoulder_roll_link"/>
    <child link="right_upper_arm_yaw_link"/>
    <origin xyz="0 0 0.12" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" velocity="3.0" effort="50"/>
  </joint>
  <link name="right_elbow_link"/>
  <joint name="right_elbow" type="revolute">
    <parent link="right_upper_arm_yaw_link"/>
    <child link="right_elbow_link"/>
    <origin xyz="0 0 0.18" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.8" upper="2.8" velocity="3.0" effort="50"/>
  </joint>
  <link name="right_wrist_yaw_link"/>
  <joint name="right_wrist_yaw" type="revolute">
    <parent link="right_elbow_link"/>
    <child link="right_wrist_yaw_link"/>
    <origin xyz="0 0 0.13" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" velocity="3.0" effort="50"/>
  </joint>
  <link name="right_wrist_pitch_link"/>
  <joint name="right_wrist_pitch" type="revolute">
    <parent link="right_wrist_yaw_link"/>
    <child link="right_wrist_pitch_link"/>
    <origin xyz="0 0 0.12" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.8" upper="2.8" velocity="3.0" effort="50"/>
  </joint>
  <link name="right_hand"/>
  <joint name="right_hand_joint" type="fixed">
    <parent link="right_wrist_pitch_link"/>
    <child link="right_hand"/>
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
  </joint>
</robot>
