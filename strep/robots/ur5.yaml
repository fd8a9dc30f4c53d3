# Universal Robots UR5 with the fixed two-finger gripper of example-robot-data's
# ur5_gripper.urdf (three boxes on tool0: fingers 0.06 m apart at their centres, 0.05 m
# long). The URDF has no TCP frame between the fingers: one is added on tool0, 0.05 m out
# along the flange axis, turned 90 deg about it so that its y axis is the jaws' opening
# direction (tool0's x). The fingers do not move: the jaw range is their fixed 0.055 m
# inner gap (planning with the gripper open, as on the Panda).
name: ur5
urdf: ur_description/urdf/ur5_gripper.urdf
srdf: ur_description/srdf/ur5_gripper.srdf
arm_joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint]
tcp:
  frame: strep_tcp
  parent: tool0
  xyz: [0.0, 0.0, 0.05]
  rpy: [0.0, 0.0, 1.5707963267948966]
ready: [0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]   # tool down, 0.49 m in front, 0.43 m up
gripper:
  jaw_min_m: 0.0
  jaw_max_m: 0.055
  links: [tool0, ee_link, wrist_3_link]
limits:
  # UR publishes no per-joint acceleration or jerk limits (its controller caps the
  # acceleration at run time); these are the values strep assumes, not a data sheet's.
  acceleration: [8.0, 8.0, 8.0, 12.0, 12.0, 12.0]
  jerk: [4000.0, 4000.0, 4000.0, 6000.0, 6000.0, 6000.0]
collision:
  spheres_per_link:
    base_link: 2
    shoulder_link: 2
    upper_arm_link: 5
    forearm_link: 5
    wrist_1_link: 2
    wrist_2_link: 2
    wrist_3_link: 2
    tool0: 3
  base_links: [base_link, shoulder_link]
  table_term_exempt: [upper_arm_link]
  disabled_pairs:
    - [upper_arm_link, wrist_1_link]   # SRDF-adjacent through the elbow's offset
reach_m: 0.85
# the fixed 55 mm gap is narrower than the Panda's 80 mm jaws the world's objects are made
# for (the sponge is 62 mm across): strep world --robot ur5 makes the free objects
# 55 / 80 times smaller (strep.world.jaws); the layouts stay (within the 0.85 m reach)
world_object_scale: 0.6875
wrist_joint: 5
ik_seeds:
  - [0.0, -1.2, 1.9, -2.27, -1.5708, 0.0]     # elbow higher, tool down
  - [0.0, -2.0, -1.5708, -1.1, 1.5708, 0.0]   # elbow-down branch
source: URDF (position, velocity); acceleration and jerk assumed (see the comment)
