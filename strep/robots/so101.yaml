# The SO-101 arm (TheRobotStudio SO-ARM100 project; example-robot-data so101.urdf): five
# arm joints and a one-joint gripper (a fixed jaw and a jaw swinging about the "gripper"
# joint). For planning the gripper joint is locked at 0.42 rad, which opens the jaw
# tips 0.035 m apart. The URDF's gripper_frame_link (the maker's gripper frame) sits near
# the fixed jaw's tip with its z axis along the approach; the TCP is added between the two
# jaws at its height, turned 90 deg about z so that its y axis is the jaws' opening
# direction. The jaw meshes then reach 6.3 mm past the TCP (Panda fingers 9.5 mm, xArm7
# pads 8 mm, UR5 10 mm); 8 mm further back (14.3 mm) a top-down grasp at half the height
# of the SO-101 world's 15 mm sponge put the jaws 6.6 mm into the table (docs/robots.md).
# There is no SRDF: links joined by a joint are not checked against each other.
name: so101
urdf: so_arm_description/urdf/so101.urdf
arm_joints: [shoulder_pan, shoulder_lift, elbow_flex, wrist_flex, wrist_roll]
tcp:
  frame: strep_tcp
  parent: gripper_frame_link
  xyz: [-0.0175, 0.0, 0.0]
  rpy: [0.0, 0.0, 1.5707963267948966]
ready: [0.0, -0.3, 0.3, 1.5, 0.0]
gripper:
  jaw_min_m: 0.0
  jaw_max_m: 0.035
  locked_joints: {gripper: 0.42}
  links: [gripper_link, moving_jaw_so101_v1_link]
  # gripper_link is L-shaped (servo body + fixed jaw): its one convex hull takes in up to
  # 7 mm of the space between the jaws (tests/robots/test_robot_models.py); the
  # open-gripper fit check covers it by one hull per slab instead
  fit_slabs: {gripper_link: 6}
limits:
  # Feetech STS3215 servos: ~ 6 rad/s no-load at 12 V; the URDF's 10 rad/s is above it.
  # No acceleration or jerk limits are published: assumed.
  velocity: [3.0, 3.0, 3.0, 3.0, 3.0]
  acceleration: [10.0, 10.0, 10.0, 10.0, 10.0]
  jerk: [5000.0, 5000.0, 5000.0, 5000.0, 5000.0]
collision:
  spheres_per_link:
    base_link: 4
    shoulder_link: 3
    upper_arm_link: 4
    lower_arm_link: 4
    wrist_link: 2
    gripper_link: 4
    moving_jaw_so101_v1_link: 2
  base_links: [base_link, shoulder_link]
  disabled_pairs:
    - [gripper_link, moving_jaw_so101_v1_link]
  disabled_sphere_pairs:          # servo stacks across the tiny shoulder and wrist links
    - [base_link, upper_arm_link]
    - [lower_arm_link, gripper_link]
reach_m: 0.3
# the URDF's wrist-roll axis is tilted 2.8 deg (0.049 rad) out of the arm's plane: a 6D
# pose is met up to that tilt (IK and the grasp accept 0.05 rad)
ik_rotation_tolerance_rad: 0.05
ik_rotation_weight: 0.01
# the world (strep world --robot so101) is scaled about the base by the jaw ratio
# 35 mm / 80 mm (the Panda's): objects fit the jaws and the layouts fall within reach
world_scale: 0.4375
ik_seeds:
  - [0.0, 0.0, 0.0, 1.5, 0.0]
  - [0.0, -1.0, 1.0, 1.5, 0.0]
source: URDF (position); STS3215 data sheet (velocity); acceleration and jerk assumed
