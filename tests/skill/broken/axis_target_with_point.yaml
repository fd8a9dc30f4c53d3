# yaml-language-server: $schema=../../schemas/skill.schema.json
# Microwave opening (paper Sec. IV, axis): swing the door about its vertical hinge; the
# door's pose is tracked relative to the hinge axis.
strep: 1
name: microwave_opening
version: 1.0.0
instruction: Open the microwave door.
objects: {manipulated: microwave_door, target: door_hinge}
geometry: axis
phases:
  - name: open
    frames: [0, 99]
    motion: retain_video
    reference: target        # rotation about the hinge axis
    orientation:
      mode: full_tracking
source:
  target: {point: [0.58, -0.20, 0.15], normal: [0, 0, 1]}   # hinge on the left edge
  object_pose: {position: [0.50, -0.02, 0.15], quaternion: [0, 0, 0, 1]}
  files: {}
provenance:
  created: '2026-12-13T12:00:00Z'
  vlm: hand-written
  video: microwave_opening_source.mp4
