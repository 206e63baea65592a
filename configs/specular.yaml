# The specular exponent n from 1 to 200 against the segment exponent k.
name: specular
description: Specular-only error of the combined methods for n from 1 to 200 and k from 1 to 5.
image: {width: 512, height: 512}
camera: {origin: [0.0, 0.0, 4.0], target: [0.0, 0.0, 0.0], fov: 35}
scenes:
  - {name: sphere, shape: uv_sphere, density: 64}
lights:
  - {type: directional, direction: [-0.5, -0.6, -1.0], intensity: 1.0}
material: {kd: 0.7, ks: 0.3, n: 20}
sweep:
  method: [phong, gouraud, segment, dichotomy]
  component: [specular, both]
  n: [1, 2, 5, 10, 20, 50, 100, 200]
  k: [1, 2, 3, 4, 5]
  approx: [linear]
ref: [phong]
timing: {warmup: 1, repeats: 3}
