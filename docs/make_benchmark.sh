#!/bin/sh
# Regenerates docs/benchmark/ (the store, results.json, figures, report.md, report.html) on the
# BAT: every strategy at its default batch sizes with seeds 0-9, then local penalization at
# batch sizes 1, 3 and 4 and doe-es with seeds 10-19 as well (20 seeds for those cells).
# The second command adds to the first one's store (--resume); the report covers both.
set -e
OUT=${1:-docs/benchmark}
codesign-bo benchmark --seeds 0-9 --workers 2 --out "$OUT" --resume
codesign-bo benchmark --strategies local-penalization,doe-es --batch-sizes 1,3,4 --seeds 10-19 \
    --workers 2 --out "$OUT" --resume
codesign-bo recommend --results "$OUT" | tee "$OUT/recommendation.txt"
