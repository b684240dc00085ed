# The main pipeline: every decomposition stage that exists so far. Its default source renders
# synthetic rooms (no data to fetch); `panodecomp run pipelines/decompose.yaml --input DIR`
# runs it on a directory of real panoramas instead. Model paths are relative to the working
# directory (run from the repository root).
#
# Ports are wired by name: each stage's input ports (`image`, `hdr`, `semantic`) are fed by
# the one stage that provides them, and `inputs: { port: stage }` says which where several
# could. The synthetic source's ground truth has its own ports (`gt.semantic`,
# `gt.sunlight`), which only evaluation kinds may read: nothing here can run on it.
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
  - id: preview
    kind: preview
    params: { width: 512, semantic_overlay: 0.35 }
sink:
  dir: ../out/decompose
