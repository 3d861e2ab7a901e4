#!/usr/bin/env bash
# The long stereo trainings of issue 20 on 2 shared CPU cores: one cache of 500 training scenes
# per condition rendered once, hard-negative mining, warm-up + cosine learning rate, 10x the
# steps of the first shipped nets; base runs side by side, then the bubble transfers from them.
#
#   scripts/train-stereo-long.sh CODE_DIR RUNS_DIR        # CODE_DIR: a copy of python/ (uwcore
#                                                          # with its built extension)
#
# Every step is resumable: rerunning this script (or one run's command line, printed into
# RUNS_DIR/README.txt) continues where the runs stopped (bit-identical to an uninterrupted run:
# batches are seeded by the step, optimiser and RNG state are in last.pt, the cached scenes are
# the rendered bits). Runs that are finished are only re-exported. Seeds: training 1 000 000 -
# 1 000 499 (base, no bubbles) and 1 500 000 - 1 500 499 (transfer, no bubbles and every preset),
# validation 2 000 000 - 2 000 011; no evaluation seed (10 000 - 999 999) is used.
set -u
CODE=${1:?usage: train-stereo-long.sh CODE_DIR RUNS_DIR}
RUNS=${2:?usage: train-stereo-long.sh CODE_DIR RUNS_DIR}
PY=${PY:-/work/main/.venv/bin/python}
CACHE=${CACHE:-/work/runs/cache/stereo}
VALCACHE=${VALCACHE:-/work/runs/cache/stereo-val}
mkdir -p "$RUNS/logs"
export PYTHONPATH="$CODE" OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 RAYON_NUM_THREADS=1
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp/uw-xdg-$(id -u)}
mkdir -p "$XDG_RUNTIME_DIR" && chmod 700 "$XDG_RUNTIME_DIR"

COMMON=(--train-scenes 500 --cache "$CACHE" --val-cache "$VALCACHE" --hard-negatives 4 --threads 1)
BASE=(--hard-start 0.1 --warmup-steps 500)
TRANS=(--bubbles mixed --train-start 500000 --lr 1e-4 --epochs 24 --steps-per-epoch 250 --hard-start 0 --warmup-steps 100)
FCN=(--head-hidden 128)

train() { # name, args...
    local name=$1
    shift
    echo "$(date -Is) start $name" >>"$RUNS/logs/supervisor.log"
    nice -n 19 "$PY" -m uwcore.train stereo --out "$RUNS/$name" "$@" >>"$RUNS/logs/$name.log" 2>&1
    echo "$(date -Is) end $name rc=$?" >>"$RUNS/logs/supervisor.log"
}

# 1. The validation triplets and the base training scenes, rendered once (2 threads).
RAYON_NUM_THREADS=2 nice -n 19 "$PY" -m uwcore.train stereo --out "$RUNS/prepare" --net ms-cnn-lin \
    "${COMMON[@]}" --prepare-only >>"$RUNS/logs/prepare-base.log" 2>&1

# 2. The base runs side by side; the transfer scenes are rendered meanwhile.
train mc-cnn-fast --net mc-cnn-fast "${COMMON[@]}" "${BASE[@]}" --epochs 100 --steps-per-epoch 350 &
train ms-cnn-lin --net ms-cnn-lin "${COMMON[@]}" "${BASE[@]}" --epochs 80 --steps-per-epoch 250 &
LIN=$!
train ms-cnn-fcn --net ms-cnn-fcn "${FCN[@]}" --head-init diff "${COMMON[@]}" "${BASE[@]}" --epochs 80 --steps-per-epoch 250 &
FCNPID=$!
nice -n 19 "$PY" -m uwcore.train stereo --out "$RUNS/prepare-trans" --net ms-cnn-lin "${COMMON[@]}" "${TRANS[@]}" \
    --prepare-only >>"$RUNS/logs/prepare-trans.log" 2>&1

# 3. Each transfer once its base is done (finished: summary.json says so).
finished() { "$PY" -c "import json,sys; sys.exit(0 if json.load(open('$1/summary.json'))['finished'] else 1)" 2>/dev/null; }
(wait_for() { while kill -0 "$1" 2>/dev/null; do sleep 60; done; }
 wait_for $LIN
 finished "$RUNS/ms-cnn-lin" && train ms-cnn-lin-trans --net ms-cnn-lin --init "$RUNS/ms-cnn-lin" "${COMMON[@]}" "${TRANS[@]}") &
(wait_for() { while kill -0 "$1" 2>/dev/null; do sleep 60; done; }
 wait_for $FCNPID
 finished "$RUNS/ms-cnn-fcn" && train ms-cnn-fcn-trans --net ms-cnn-fcn "${FCN[@]}" --init "$RUNS/ms-cnn-fcn" "${COMMON[@]}" "${TRANS[@]}") &
wait
echo "$(date -Is) all done" >>"$RUNS/logs/supervisor.log"
