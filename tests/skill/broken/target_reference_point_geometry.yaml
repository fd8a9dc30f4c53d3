# yaml-language-server: $schema=../../schemas/skill.schema.json
# Apple placement (paper Sec. IV, point): move the apple onto the plate; only where it ends
# up matters, so the orientation is free.
strep: 1
name: apple_placement
version: 1.0.0
instruction: Put the apple on the plate.
objects: {manipulated: apple, target: plate}
geometry: point
phases:
  - name: transport
    frames: [0, 44]          # pick up and carry towards the plate
    motion: transition
  - name: place
    frames: [45, 89]
    motion: retain_video
    reference: target        # the set-down motion, relative to the plate centre
    orientation:
      mode: axis_constrained
      axis: {object_axis: [0, 0, 1], reference: target, relation: aligned}
      residual: free
source:
  target: {point: [0.58, 0.15, 0.012]}
  object_pose: {position: [0.40, -0.10, 0.04], quaternion: [0, 0, 0, 1]}
  files: {}
provenance:
  created: '2026-12-13T12:00:00Z'
  vlm: hand-written
  video: apple_placement_source.mp4
