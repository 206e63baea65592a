# Beyond the paper: the paper's methods against error-guaranteed adaptive segments, segments
# across triangles (rowseg), 2D tiles and variable rate shading, on low and high mesh density,
# on analytic shapes and on a scanned mesh (the Stanford bunny: needs the `models` extra).
name: beyond
description: Paper methods and the methods beyond it on sphere, torus and bunny at low and high density, two references.
image: {width: 512, height: 512}
camera: {origin: [0.0, 1.2, 3.6], target: [0.0, 0.0, 0.0], fov: 40}
scenes:
  - {name: sphere, shape: uv_sphere, density: [24, 256]}
  - {name: torus, shape: torus, density: [24, 192]}
  - {name: bunny, shape: model, model: bunny, density: [4000, 0]}   # a loaded mesh (models extra)
lights:
  - {type: directional, direction: [-1.0, -1.0, -1.0], intensity: 0.8}
  - {type: point, position: [2.5, 2.0, 3.0], intensity: 6.0}
material: {kd: 0.7, ks: 0.3, n: 30}
sweep:
  method: [gouraud, phong, segment, dichotomy, adaptive, rowseg, tile, vrs]
  k: [2, 3]
  approx: [linear]
  tau: [0.001, 0.01]            # adaptive: relative error tolerance
  k_max: [4]                    # adaptive: largest segment 2^k_max
  max_angle: [10.0]
  max_depth: [0.05]
ref: [phong, ground_truth]
timing: {warmup: 1, repeats: 5}
images:
  select:
    - {scene: torus, density: 192, k: 3}
    - {scene: torus, density: 192, method: phong}
