# yaml-language-server: $schema=../../schemas/skill.schema.json
# Table wiping (paper Fig. 2, plane): bring the sponge down to the table, then wipe back and
# forth keeping the sponge flat on the table; the contact offset keeps its face on the plane.
strep: 0                      # the pre-release draft format
name: table_wiping
version: 1.0.0
instruction: Wipe the mark off the table with the sponge.
objects: {manipulated: sponge, target: table}
geometry: plane
phases:
  - name: approach
    window: [0, 34]
    motion: transition
  - name: wipe
    window: [35, 129]        # back-and-forth strokes, replayed on the table plane
    motion: retain_video
    reference: target
    orientation:
      mode: axis_constrained
      axis:
        object_axis: [0, 0, 1]   # the sponge's up direction stays along the table normal
        reference: target
        relation: aligned
      residual: free
source:
  target: {point: [0.55, 0.05, 0.0], normal: [0, 0, 1]}
  object_pose: {position: [0.40, 0.20, 0.02], quaternion: [0, 0, 0, 1]}
  files: {}
provenance:
  created: '2026-12-13T12:00:00Z'
  vlm: hand-written
  video: table_wiping_source.mp4
