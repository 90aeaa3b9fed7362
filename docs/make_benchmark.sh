#!/bin/sh
# Regenerates docs/benchmark/ (the store, results.json, figures, report.md, report.html,
# recommendation.txt/.json) on the BAT: every strategy at the batch sizes it is benchmarked at
# (local penalization 1, 3, 4 and 8; doe-es 9; qlognei, thompson, joint-qlognei and random 4)
# with seeds 0-49, so every cell has 50 seeds; then docs/benchmark-lab/ on the virtual water
# channel (bat-lab, default profile, noise-aware loops): the lab-only strategies (local
# penalization, qLogNEI, Thompson sampling, joint qLogNEI and random search with 4 designs per
# batch, local penalization also with 1, 3 and 8, the paper's baseline doe-es with 9) and the
# two simulation-informed strategies (4 per batch), seeds 0-49 (LAB_SEEDS).
#
#   sh docs/make_benchmark.sh [OUT]                 # a process pool of WORKERS (default 2)
#   DASK_ADDRESS=host:8786 sh docs/make_benchmark.sh # the tasks on a Dask cluster
#
# The store keeps every finished task: rerunning resumes (runs only the missing tasks) and
# rewrites the report; delete OUT to recompute from scratch.  The report lists every
# invocation that filled the store.
set -e
OUT=${1:-docs/benchmark}
SEEDS=${SEEDS:-0-49}
if [ -n "$DASK_ADDRESS" ]; then
    RUN="--executor dask --address $DASK_ADDRESS"
else
    RUN="--workers ${WORKERS:-2}"
fi
# shellcheck disable=SC2086  # $RUN is two options
codesign-bo benchmark --seeds "$SEEDS" $RUN --out "$OUT" --resume
codesign-bo recommend --results "$OUT" | tee "$OUT/recommendation.txt"
LAB=${LAB_OUT:-docs/benchmark-lab}
# shellcheck disable=SC2086
codesign-bo benchmark --plant bat-lab \
    --strategies local-penalization,qlognei,thompson,joint-qlognei,random,doe-es,sim-informed,sim-transfer \
    --batch-sizes 4 --seeds "${LAB_SEEDS:-0-49}" $RUN --out "$LAB" --resume
# shellcheck disable=SC2086
codesign-bo benchmark --plant bat-lab --strategies local-penalization \
    --batch-sizes 1,3,8 --seeds "${LAB_SEEDS:-0-49}" $RUN --out "$LAB" --resume
codesign-bo recommend --results "$LAB" | tee "$LAB/recommendation.txt"
