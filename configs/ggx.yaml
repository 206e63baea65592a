# A physically based specular lobe (GGX/Cook-Torrance, Fresnel F0 = ks) as the exact shading function,
# with four lights: how the methods that take any exact shading function fare (dichotomy and adaptive
# are tied to the Blinn-Phong lobe and do not take it).
name: ggx
description: GGX/Cook-Torrance as the exact shading function, four lights, sphere and torus at low and high density.
image: {width: 512, height: 512}
camera: {origin: [0.0, 1.2, 3.6], target: [0.0, 0.0, 0.0], fov: 40}
scenes:
  - {name: sphere, shape: uv_sphere, density: [24, 256]}
  - {name: torus, shape: torus, density: [24, 192]}
lights:
  - {type: directional, direction: [-1.0, -1.0, -1.0], intensity: 0.6}
  - {type: directional, direction: [1.0, -0.5, -1.0], intensity: 0.4}
  - {type: directional, direction: [0.0, 1.0, -1.0], intensity: 0.3}
  - {type: point, position: [2.5, 2.0, 3.0], intensity: 5.0}
material: {kd: 0.6, ks: 0.04, model: ggx, roughness: 0.25}
sweep:
  method: [gouraud, phong, segment, rowseg, tile, vrs]
  k: [2, 3]
ref: [phong, ground_truth]
timing: {warmup: 1, repeats: 5}
