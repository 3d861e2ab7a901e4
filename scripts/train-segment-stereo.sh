#!/usr/bin/env bash
# The long stereo-cue U-Net training of issue 21 on shared CPU cores: the segmentation U-Net
# with the rectified right view as 3 extra input channels (6 in all), a boundary-weighted
# cross-entropy (thin parts: fins, tails), the bubble presets that cover the target weighted up
# (much-near, much-far 1.5 each; none, little-near, little-far 1 each), 90 % of the scenes with
# clutter behind the target (walls, floors and up to three other bodies: the segmentation
# config's), no flips and no rotation (they would break the rectified geometry).
#
#   scripts/train-segment-stereo.sh CODE_DIR RUN_DIR [extra flags]   # CODE_DIR: a copy of
#                                                                    # python/ (uwcore + its
#                                                                    # built extension)
#
# Resumable: rerunning the same command continues from RUN_DIR/last.pt bit-identically (batches
# are seeded by the step; optimiser and RNG states are in the checkpoint; the rendered frames
# are cached in RUN_DIR/data). `kill -TERM <python pid>` checkpoints, exports and exits; a
# SIGKILL loses at most --eval-every steps. A finished run is only re-exported.
# Seeds: training 1 600 000 - 1 601 199 (train split, index 600 000), validation
# 2 600 000 - 2 600 095 (validation split, index 600 000); no evaluation seed (10 000 - 999 999).
set -u
CODE=${1:?usage: train-segment-stereo.sh CODE_DIR RUN_DIR [extra flags]}
RUN=${2:?usage: train-segment-stereo.sh CODE_DIR RUN_DIR [extra flags]}
shift 2
PY=${PY:-$(cd "$(dirname "$0")/.." && pwd)/.venv/bin/python}
export PYTHONPATH="$CODE" OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 RAYON_NUM_THREADS=1
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp/uw-xdg-$(id -u)}
mkdir -p "$XDG_RUNTIME_DIR" && chmod 700 "$XDG_RUNTIME_DIR"
mkdir -p "$RUN"
exec nice -n 19 "$PY" -m uwcore.train segment --out "$RUN" \
    --stereo --no-flip --rotate-deg 0 \
    --boundary-weight 4 --boundary-px 2 \
    --bubble-weights 1 1 1 1.5 1.5 \
    --train-start 600000 --train-scenes 1200 --val-start 600000 --val-scenes 96 \
    --size 320 240 --crop 192 160 --levels 5 --base 12 --cap 96 \
    --batch-size 8 --steps 30000 --eval-every 1000 --log-every 50 --lr 2e-3 \
    --threads 1 "$@"
