# Virtual staging on top of the decomposition (paper, section 8): a new floor material, a
# moved sun, inserted furniture and the ambient image's albedo, written under
# out/stage/<scene>/staged/NAME/ (rgb.png, edit.json). Edits are in the camera frame with
# camera height 1 (CONVENTIONS.md, edit.json). Paths are relative to the working directory
# (run from the repository root; the meshes and textures are the shared data's).
#
# The staging stages read the predicted decomposition through their ports (image, semantic,
# hdr, layout, sun, diffuse, ambient), each fed by the one stage providing it.
name: stage
source:
  synth: { count: 4, seed: 1 }
  size: 256x512
  workers: 2
queue: { capacity: 8, max_mib: 256 }
retry: { max_attempts: 2, backoff_ms: 200 }
stages:
  - id: hdr
    kind: hdr
  - id: semantic
    kind: semantic
  - id: layout
    kind: layout
  - id: masks
    kind: coarse_masks
  - id: effects
    kind: effects             # image <- input, layout <- layout
    params: { height: 128 }
  - id: sun
    kind: sun_direction
  - id: diffuse
    kind: diffuse
  - id: ambient
    kind: ambient
  - id: floor
    kind: floor_material
    params:
      albedo_texture: ../shared/data/textures/wood_floor_diff_1k.jpg
      tile_size: 0.8
      roughness: 0.15
      specular: 0.04
  - id: new_sun
    kind: sun_change
    params: { elevation_deg: 35, azimuth_deg: 60 }
  - id: furniture
    kind: insert
    params:
      objects:
        - { mesh: ../shared/data/models/spot.obj, position: [0.0, 1.2], rotation_deg: 30, scale: 0.45 }
        - { mesh: ../shared/data/models/teapot.obj, position: [0.8, 1.0], rotation_deg: -20, scale: 0.12, albedo: [0.7, 0.7, 0.75] }
  - id: albedo
    kind: albedo
sink:
  dir: ../out/stage
  stages: [input, semantic, layout, sun, diffuse, ambient, floor, new_sun, furniture, albedo]
