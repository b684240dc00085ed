# The main pipeline: every stage that exists so far. Its default source renders synthetic
# rooms (no data to fetch); `panodecomp run pipelines/decompose.yaml --input DIR` runs it on
# a directory of real panoramas instead. Model paths are relative to the working directory
# (run from the repository root).
#
# Everything is predicted from the panorama alone: semantics (stage `semantic`), the
# lighting effects (stage `effects`), the sun direction, found by the fine search on the
# PREDICTED sunlight (stage `sun`), the diffuse image (stage `diffuse`: specular removal),
# the ambient image (stage `ambient`: sunlight removal by semantic-aware inpainting) and
# the full-resolution components (stage `hires`, under hires/); no stage reads ground truth.
# The written spec.png and sunlight.png are those of the removal stages (spec = I - diffuse,
# sunlight = diffuse - ambient, exactly additive in 8 bits), so the sink leaves out the
# effects stage's own detection images (its predictions still feed `sun`, `diffuse` and
# `ambient`).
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
    kind: semantic
    inputs: [input, hdr]
  - id: layout
    kind: layout
    inputs: [semantic]
  - id: masks
    kind: coarse_masks
    inputs: [semantic, input]
  - id: effects
    kind: effects
    params: { height: 128 }
    inputs: [input]
  - id: sun
    kind: sun_direction
    inputs: [semantic, masks, effects]
  - id: diffuse
    kind: diffuse
    inputs: [input, effects]
  - id: ambient
    kind: ambient
    inputs: [diffuse, effects, semantic, masks]
  - id: hires
    kind: hires
    inputs: [input, diffuse, ambient]
  - id: preview
    kind: preview
    params: { width: 512, semantic_overlay: 0.35 }
    inputs: [semantic, input]
sink:
  dir: ../out/decompose
  stages: [input, hdr, semantic, layout, masks, sun, diffuse, ambient, hires, preview]
