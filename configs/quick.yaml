# The quick sweep: the README's main command. About 10 s on 2 CPU cores (after the set-up).
# Every key is documented in the README ("Config reference").
name: quick
description: Sphere at two mesh densities; all paper methods for k = 1..3 and two exponents.
backend: llvm_ad_rgb            # llvm_ad_rgb (CPU) or cuda_ad_rgb (GPU)
image: {width: 512, height: 512}
camera:
  origin: [0.0, 0.0, 4.0]
  target: [0.0, 0.0, 0.0]
  up: [0.0, 1.0, 0.0]
  fov: 35                       # horizontal, degrees
  projection: perspective       # or orthographic (screen-linear = perspective-correct)
scenes:
  - {name: sphere, shape: uv_sphere, density: [16, 64]}   # density = slices of the UV sphere
lights:
  - {type: directional, direction: [-1.0, -1.0, -1.0], intensity: 1.0}
material: {kd: 0.7, ks: 0.3, n: 20, ka: 0.0}
sweep:
  method: [flat, gouraud, phong, segment, dichotomy]
  k: [1, 2, 3]                  # segment length 2^k (segment, dichotomy only)
  n: [10, 50]                   # specular exponent
  approx: [linear]              # dichotomy only: exact | linear | quadratic | [c0, c1, ...]
  end: [extrapolate]            # last segment of a span: extrapolate (paper) | clamp
  component: [both]             # diffuse | specular | both
ref: [phong]
timing: {warmup: 2, repeats: 10}
images:
  select:                       # runs matching an entry get PNG + EXR + error heat map
    - {density: 16, n: 50, k: 3}
    - {density: 16, n: 50, method: phong}
    - {density: 16, n: 50, method: gouraud}
    - {density: 16, n: 50, method: flat}
