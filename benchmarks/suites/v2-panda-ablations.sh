#!/usr/bin/env bash
# failbench v2, the Panda suite's Tri-Info ablations (G2): the window sweep, the triplet against all eight
# metrics, and one metric through a GRU against a logistic regression, in-domain on ACT pull, three seeds
# (benchmarks/suites/v2-panda-ablations.toml), on the Panda suite's store.
#
#   bash benchmarks/suites/v2-panda-ablations.sh [train|collect|run|publish|all]   (default: all)
#
# train and collect are the Panda suite's own stages (benchmarks/suites/v2-panda.sh; both resume, so after
# that suite they cost nothing); run is this matrix on two workers into runs/v2-panda/ablations; publish
# writes leaderboards/v2-panda-ablations/ and, from benchmarks/suites/findings.py, its findings.md (the
# comparisons with their paired intervals).
set -euo pipefail
cd "$(dirname "$0")/../.."
export HF_HUB_OFFLINE=1 HF_HOME="$PWD/.cache/huggingface" OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
FB=.venv/bin/failbench
OUT=runs/v2-panda  # the matrix names its store relative to itself: ../../runs/v2-panda/store
BOARD=leaderboards/v2-panda-ablations

stage_train() { bash benchmarks/suites/v2-panda.sh train; }
stage_collect() { bash benchmarks/suites/v2-panda.sh collect; }
stage_run() { $FB run benchmarks/suites/v2-panda-ablations.toml --out "$OUT/ablations" --workers 2; }
stage_publish() {
  $FB publish "$OUT/ablations" --out "$BOARD" --name "failbench v2: Tri-Info ablations on Panda pull" \
    --notes benchmarks/suites/v2-panda-ablations.md
  .venv/bin/python benchmarks/suites/findings.py "$OUT/ablations" > "$BOARD/findings.md"
}

SUITE_STAGE=${1:-all} source benchmarks/suites/stages.sh
