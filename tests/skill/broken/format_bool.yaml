# yaml-language-server: $schema=../../schemas/skill.schema.json
# Upright bottle placement (paper Sec. IV, point_normal): carry the bottle to the plate and
# set it down with its upright axis aligned with the plate normal; the rotation about that
# axis is left to the optimizer.
strep: true
name: bottle_placement
version: 1.0.0
instruction: Place the bottle upright on the plate.
objects: {manipulated: bottle, target: plate}
geometry: point_normal
phases:
  - name: approach
    frames: [0, 39]          # lift and carry: only a soft pull towards the video
    motion: transition
  - name: place
    frames: [40, 95]
    motion: retain_video
    reference: target        # the last 56 frames are replayed relative to the plate
    orientation:
      mode: axis_constrained
      axis:
        object_axis: [0, 0, 1]   # the bottle's up direction at the start of the video
        reference: target        # the plate normal
        direction: null
        relation: aligned
      residual: free
source:
  target: {point: [0.55, 0.10, 0.012], normal: [0, 0, 1]}
  object_pose: {position: [0.42, -0.12, 0.095], quaternion: [0, 0, 0, 1]}
  files: {}
provenance:
  created: '2026-12-13T12:00:00Z'
  vlm: hand-written
  video: bottle_placement_source.mp4
