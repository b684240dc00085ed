# The main pipeline: every decomposition stage that exists so far. Its default source renders
# synthetic rooms (no data to fetch); `panodecomp run pipelines/decompose.yaml --input DIR`
# runs it on a directory of real panoramas instead. Model paths are relative to the working
# directory (run from the repository root).
#
# Ports are wired by name: each stage's input ports (`image`, `hdr`, `semantic`) are fed by
# the one stage that provides them, and `inputs: { port: stage }` says which where several
# could. The synthetic source's ground truth has its own ports (`gt.semantic`,
# `gt.sunlight`), which only evaluation kinds may read: nothing here can run on it.
#
# Everything is predicted from the panorama alone: semantics, HDR, the room layout, the
# lighting effects (stage `effects`: spec.png, sunlight.png; it reads the panorama and the
# floor's mirror image of the room through the predicted layout) and the sun direction,
# found by the fine search on the PREDICTED sunlight (stage `sun`).
#
# The removal stages complete the decomposition: `diffuse` (specular removal), `ambient`
# (sunlight removal by semantic-aware inpainting) and `hires` (the components at the
# original resolution, under hires/). The written spec.png and sunlight.png are those of the
# removal stages (spec = I - diffuse, sunlight = diffuse - ambient, exactly additive in 8
# bits), so the sink leaves out the effects stage's own detection images (its predictions
# still feed `sun`, `diffuse` and `ambient`).
name: decompose
source:
  synth: { count: 8, seed: 1 }
  size: 256x512
  workers: 2
queue: { capacity: 8, max_mib: 256 }
retry: { max_attempts: 3, backoff_ms: 200 }
stages:
  - id: hdr
    kind: hdr
  - id: semantic
    kind: semantic            # image <- input, hdr <- hdr (lamp rule)
  - id: layout
    kind: layout              # semantic <- semantic
  - id: masks
    kind: coarse_masks        # image <- input, semantic <- semantic
  - id: effects
    kind: effects             # image <- input, layout <- layout (the floor's mirror image
                              # of the room); provides spec, sunlight
    params: { height: 128 }
  - id: sun
    kind: sun_direction       # semantic <- semantic, sunlight <- effects, sun_coarse <- masks
                              # (window labels on predicted sunlight relabelled first)
  - id: diffuse
    kind: diffuse             # image <- input, spec <- effects
  - id: ambient
    kind: ambient             # diffuse <- diffuse, sunlight <- effects, semantic, coarse_sun <- masks
  - id: hires
    kind: hires               # image, image_full <- input, diffuse, ambient
  - id: preview
    kind: preview
    params: { width: 512, semantic_overlay: 0.35 }
sink:
  dir: ../out/decompose
  stages: [input, hdr, semantic, layout, masks, sun, diffuse, ambient, hires, preview]
