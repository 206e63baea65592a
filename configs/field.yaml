# Against the field: the paper's methods, the methods beyond it and four published adaptive-shading
# methods (checkerboard, DACS, luminance-variance VRS, content-adaptive shading) on one camera
# path, with ColorVideoVDP's JOD (needs the `vdp` extra) beside the error metrics, for the
# equal-quality and equal-time tables (equal_quality.csv, equal_time.csv). The bunny needs the
# `models` extra.
name: field
description: Every method on a short orbit of sphere, torus and bunny, with JOD, for equal-quality speed-ups.
image: {width: 512, height: 512}       # 128² until issue 22: a call then took 0.03-0.07 ms, mostly overhead
camera:
  origin: [0.0, 1.2, 3.6]
  target: [0.0, 0.0, 0.0]
  fov: 40
  path: {orbit: {frames: 3, degrees: 10}}
scenes:
  - {name: sphere, shape: uv_sphere, density: 32}
  - {name: torus, shape: torus, density: 48}
  - {name: bunny, shape: model, model: bunny, density: 4000}
lights:
  - {type: directional, direction: [-1.0, -1.0, -1.0], intensity: 0.8}
  - {type: point, position: [2.5, 2.0, 3.0], intensity: 6.0}
material: {kd: 0.7, ks: 0.3, n: 30}
sweep:
  method: [flat, gouraud, phong, segment, dichotomy, adaptive, rowseg, tile, vrs, blockseg,
           checkerboard, dacs, lumvrs, cas]
  k: [1, 2, 3]
  approx: [linear]
  tau: [0.001, 0.01]              # adaptive
  dacs_threshold: [0.0001, 0.001] # dacs: luminance variance under which a pixel is interpolated
  tile_size: [8, 16]              # lumvrs, cas
  variance_cutoff: [0.005, 0.02]  # lumvrs
  sensitivity: [0.25, 0.5]        # cas
ref: [phong, ground_truth]
metrics: {jod: true}
timing: {warmup: 2, repeats: 10}   # with 3 repeats a DACS speed-up moved by up to 49 % between sweeps, with 10 by 16 %
images:
  select:                         # at 512² a frame's files take ~2.5 MB: four methods of the torus
    - {scene: torus, method: segment, k: 2}
    - {scene: torus, method: phong}
    - {scene: torus, method: checkerboard}
    - {scene: torus, method: cas, tile_size: 16, sensitivity: 0.5}
