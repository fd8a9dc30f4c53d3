strep: 1
skill: {name: bottle_placement, version: 1.0.0, sha256: '0000000000000000000000000000000000000000000000000000000000000000'}
instruction: Place the bottle upright on the plate.
geometry: point_normal
phases:
  - name: approach
  - name: place
    orientation:
      mode: axis_constrained
      axis: {object_axis: [0, 0, 1], reference: target, relation: aligned}
      residual: free
grounding:
  manipulated: {label: bottle, point: [212, 240], box: [190, 180, 236, 300]}
  target: {label: plate, box: [380, 250, 470, 310], surface: [[400, 280], [440, 280], [420, 300]]}
grasps:
  proposals:
    - {anchor: [212, 220], pointing: inward, opening: {cue: normal}}
    - {anchor: [212, 200], pointing: down, opening: {cue: pixels, pixels: [[200, 200], [224, 200]]}}
    - {anchor: [214, 260], pointing: inward, opening: {cue: normal}}
target: {point: [0.5, 0.12, 0.012], normal: [0, 0, 1]}
object_pose: {position: [0.40, -0.15, 0.095], quaternion: [0, 0, 0, 1]}
