# Error and speed against mesh density, for a sphere and a torus.
name: density
description: Error and speed of every method against mesh density (sphere and torus), k = 2 and 3.
image: {width: 512, height: 512}
camera: {origin: [0.0, 1.2, 3.6], target: [0.0, 0.0, 0.0], fov: 40}
scenes:
  - {name: sphere, shape: uv_sphere, density: [8, 16, 32, 64, 128, 256]}
  - {name: torus, shape: torus, density: [12, 24, 48, 96, 192]}
lights:
  - {type: directional, direction: [-1.0, -1.0, -1.0], intensity: 1.0}
material: {kd: 0.7, ks: 0.3, n: 30}
sweep:
  method: [flat, gouraud, phong, segment, dichotomy]
  k: [2, 3]
  approx: [linear]
  end: [extrapolate]
ref: [phong, ground_truth]
timing: {warmup: 1, repeats: 5}
