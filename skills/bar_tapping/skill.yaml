# yaml-language-server: $schema=../../schemas/skill.schema.json
# Bar tapping (paper Sec. IV, point_normal): tap the bar's tip on the wooden plate several
# times, keeping the bar upright; the spin about its axis is free.
strep: 1
name: bar_tapping
version: 1.0.0
instruction: Tap the bar on the wooden plate three times.
objects: {manipulated: bar, target: wooden_plate}
geometry: point_normal
phases:
  - name: approach
    frames: [0, 29]
    motion: transition
  - name: tap
    frames: [30, 119]        # three taps, replayed relative to the plate surface
    motion: retain_video
    reference: target
    orientation:
      mode: axis_constrained
      axis:
        object_axis: [0, 0, 1]
        reference: target
        relation: aligned
      residual: free
source:
  target: {point: [0.60, -0.05, 0.02], normal: [0, 0, 1]}
  object_pose: {position: [0.45, 0.15, 0.10], quaternion: [0, 0, 0, 1]}
  files: {}
provenance:
  created: '2026-12-13T12:00:00Z'
  vlm: hand-written
  video: bar_tapping_source.mp4
