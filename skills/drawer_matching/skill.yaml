# yaml-language-server: $schema=../../schemas/skill.schema.json
# Drawer matching (paper Sec. IV, full_6D_pose): pull the upper drawer out along the
# cabinet's frame until it matches the lower drawer; the full pose is tracked.
strep: 1
name: drawer_matching
version: 1.0.0
instruction: Open the upper drawer as far as the lower drawer.
objects: {manipulated: upper_drawer, target: lower_drawer}
geometry: full_6D_pose
phases:
  - name: pull
    frames: [0, 79]
    motion: retain_video
    reference: target        # expressed in the lower drawer's frame
    orientation:
      mode: full_tracking
source:
  target:
    pose: {position: [0.62, 0.0, 0.12], quaternion: [0, 0, 1, 0]}   # front faces the robot
  object_pose: {position: [0.62, 0.0, 0.26], quaternion: [0, 0, 0, 1]}
  files: {}
provenance:
  created: '2026-12-13T12:00:00Z'
  vlm: hand-written
  video: drawer_matching_source.mp4
