<?xml version="1.0"?>
<!--
  Rethink Sawyer arm, kinematics only, for the Meta-World tasks of this crate.

  Written for this repository from the published kinematic facts (envs.md section 3): joint
  origins (xyz, rpy), axes (local z), joint limits, link masses, centres of mass and inertia
  tensors. The visual geometry is primitive (cylinders, spheres, boxes) of the sizes of the
  URDF's primitive collision hints, plus a few connecting cylinders; no meshes. `head` (fixed,
  its pan joint locked as in the MJCF) and `right_hand` (1e-8 kg) carry no inertial element: the
  spec gives no inertia tensor for them, and the arm is kinematic here.

  Joint limits are the ones Meta-World's MJCF (xyz_base.xml) simulates. They equal the URDF's
  except right_j1, whose MJCF range is [-3.8, -0.5] (URDF [-3.8095, 2.2736]).

  The chain ends at `hand`, the frame of Meta-World's two-finger gripper (section 1.3): fixed to
  `right_hand` at (0, 0, 0.12) with quaternion (-1, 0, 1, 0)/sqrt(2), i.e. rpy (0, -pi/2, 0).
  The gripper itself is simulated and drawn by the environment, not by this file.
-->
<robot name="sawyer">
  <material name="arm_red"><color rgba="0.75 0.12 0.10 1"/></material>
  <material name="arm_grey"><color rgba="0.30 0.30 0.32 1"/></material>
  <material name="arm_black"><color rgba="0.08 0.08 0.09 1"/></material>

  <link name="base"/>

  <joint name="base_to_arm_base" type="fixed">
    <parent link="base"/>
    <child link="right_arm_base_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>

  <link name="right_arm_base_link">
    <inertial>
      <origin xyz="-0.0006241 -2.8025e-5 0.065404" rpy="0 0 0"/>
      <mass value="2.0687"/>
      <inertia ixx="0.0067599" iyy="0.0067877" izz="0.0074031" ixy="-4.2024e-5" ixz="-6.1904e-7" iyz="1.5888e-5"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.12" rpy="0 0 0"/>
      <geometry><cylinder radius="0.08" length="0.24"/></geometry>
      <material name="arm_grey"/>
    </visual>
  </link>

  <joint name="right_j0" type="revolute">
    <parent link="right_arm_base_link"/>
    <child link="right_l0"/>
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0503" upper="3.0503" effort="80" velocity="1.74"/>
    <dynamics damping="10" friction="5"/>
  </joint>

  <link name="right_l0">
    <inertial>
      <origin xyz="0.024366 0.010969 0.14363" rpy="0 0 0"/>
      <mass value="5.3213"/>
      <inertia ixx="0.053314" iyy="0.057902" izz="0.023659" ixy="0.0047093" ixz="0.011734" iyz="0.0080179"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.13" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.2"/></geometry>
      <material name="arm_red"/>
    </visual>
    <visual>
      <origin xyz="0.08 0 0.23" rpy="0 0 0"/>
      <geometry><sphere radius="0.07"/></geometry>
      <material name="arm_red"/>
    </visual>
  </link>

  <joint name="head_pan" type="fixed">
    <parent link="right_l0"/>
    <child link="head"/>
    <origin xyz="0 0 0.2965" rpy="0 0 0"/>
  </joint>

  <link name="head">
    <visual>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.08"/></geometry>
      <material name="arm_grey"/>
    </visual>
    <visual>
      <origin xyz="0.02 0 0.12" rpy="0 0 0"/>
      <geometry><box size="0.03 0.24 0.16"/></geometry>
      <material name="arm_black"/>
    </visual>
  </link>

  <joint name="right_j1" type="revolute">
    <parent link="right_l0"/>
    <child link="right_l1"/>
    <origin xyz="0.081 0.05 0.237" rpy="-1.5707963267948966 1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.8" upper="-0.5" effort="80" velocity="1.328"/>
    <dynamics damping="5" friction="2"/>
  </joint>

  <link name="right_l1">
    <inertial>
      <origin xyz="-0.0030849 -0.026811 0.092521" rpy="0 0 0"/>
      <mass value="4.505"/>
      <inertia ixx="0.022398" iyy="0.014613" izz="0.017295" ixy="-0.00023986" ixz="-0.00029362" iyz="-0.0060875"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.1225" rpy="0 0 0"/>
      <geometry><sphere radius="0.07"/></geometry>
      <material name="arm_red"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.12"/></geometry>
      <material name="arm_red"/>
    </visual>
    <visual>
      <origin xyz="0 -0.07 0.1425" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.14"/></geometry>
      <material name="arm_red"/>
    </visual>
  </link>

  <joint name="right_j2" type="revolute">
    <parent link="right_l1"/>
    <child link="right_l2"/>
    <origin xyz="0 -0.14 0.1425" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0426" upper="3.0426" effort="40" velocity="1.957"/>
    <dynamics damping="5" friction="2"/>
  </joint>

  <link name="right_l2">
    <inertial>
      <origin xyz="-0.00016044 -0.014967 0.13582" rpy="0 0 0"/>
      <mass value="1.745"/>
      <inertia ixx="0.025506" iyy="0.0253" izz="0.0034179" ixy="4.4101e-6" ixz="1.4955e-5" iyz="-0.0033204"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.08" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.34"/></geometry>
      <material name="arm_red"/>
    </visual>
    <visual>
      <origin xyz="0 -0.021 0.26" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.042"/></geometry>
      <material name="arm_red"/>
    </visual>
  </link>

  <joint name="right_j3" type="revolute">
    <parent link="right_l2"/>
    <child link="right_l3"/>
    <origin xyz="0 -0.042 0.26" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0439" upper="3.0439" effort="40" velocity="1.957"/>
    <dynamics damping="1" friction="0.5"/>
  </joint>

  <link name="right_l3">
    <inertial>
      <origin xyz="-0.0048135 -0.0281 -0.084154" rpy="0 0 0"/>
      <mass value="2.5097"/>
      <inertia ixx="0.01016" iyy="0.0065685" izz="0.0069078" ixy="-9.7452e-6" ixz="0.00026624" iyz="0.0030316"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.01 -0.12" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="arm_red"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
      <material name="arm_red"/>
    </visual>
    <visual>
      <origin xyz="0 -0.0625 -0.1265" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.055" length="0.125"/></geometry>
      <material name="arm_red"/>
    </visual>
  </link>

  <joint name="right_j4" type="revolute">
    <parent link="right_l3"/>
    <child link="right_l4"/>
    <origin xyz="0 -0.125 -0.1265" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9761" upper="2.9761" effort="9" velocity="3.485"/>
    <dynamics damping="2" friction="1"/>
  </joint>

  <link name="right_l4">
    <inertial>
      <origin xyz="-0.0018844 0.0069001 0.1341" rpy="0 0 0"/>
      <mass value="1.1136"/>
      <inertia ixx="0.013557" iyy="0.013555" izz="0.0013658" ixy="1.8109e-5" ixz="0.00013523" iyz="0.0010561"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.11" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.3"/></geometry>
      <material name="arm_red"/>
    </visual>
    <visual>
      <origin xyz="0 0.0155 0.275" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.05" length="0.031"/></geometry>
      <material name="arm_red"/>
    </visual>
  </link>

  <joint name="right_j5" type="revolute">
    <parent link="right_l4"/>
    <child link="right_l5"/>
    <origin xyz="0 0.031 0.275" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9761" upper="2.9761" effort="9" velocity="3.485"/>
    <dynamics damping="1" friction="0.5"/>
  </joint>

  <link name="right_l5">
    <inertial>
      <origin xyz="0.0061133 -0.023697 0.076416" rpy="0 0 0"/>
      <mass value="1.5625"/>
      <inertia ixx="0.0047328" iyy="0.0029676" izz="0.0031762" ixy="0.00011526" ixz="4.6269e-5" iyz="-0.0011557"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="arm_red"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.1"/></geometry>
      <material name="arm_red"/>
    </visual>
    <visual>
      <origin xyz="0 -0.055 0.1053" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.11"/></geometry>
      <material name="arm_red"/>
    </visual>
  </link>

  <joint name="right_j6" type="revolute">
    <parent link="right_l5"/>
    <child link="right_l6"/>
    <origin xyz="0 -0.11 0.1053" rpy="-1.5707963267948966 -0.17453 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-4.7124" upper="4.7124" effort="9" velocity="4.545"/>
    <dynamics damping="1" friction="0.5"/>
  </joint>

  <link name="right_l6">
    <inertial>
      <origin xyz="-8.0726e-6 0.0085838 -0.0049566" rpy="0 0 0"/>
      <mass value="0.3292"/>
      <inertia ixx="0.00031105" iyy="0.00021549" izz="0.00035976" ixy="1.4771e-6" ixz="-3.7074e-7" iyz="-8.4533e-6"/>
    </inertial>
    <visual>
      <origin xyz="0 0.015 -0.01" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.05"/></geometry>
      <material name="arm_grey"/>
    </visual>
  </link>

  <joint name="right_hand_joint" type="fixed">
    <parent link="right_l6"/>
    <child link="right_hand"/>
    <origin xyz="0 0 0.0245" rpy="0 0 1.5707963267948966"/>
  </joint>

  <link name="right_hand">
    <visual>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.028"/></geometry>
      <material name="arm_black"/>
    </visual>
  </link>

  <joint name="hand_joint" type="fixed">
    <parent link="right_hand"/>
    <child link="hand"/>
    <origin xyz="0 0 0.12" rpy="0 -1.5707963267948966 0"/>
  </joint>

  <link name="hand"/>
</robot>
