#!/usr/bin/env bash
# failbench v2, Tri-Info's triplet against all eight metrics out of distribution (G2), on the sim-to-sim
# suite's store.
#
#   bash benchmarks/suites/v2-sim2sim-ablations.sh [train|collect|run|publish|all]   (default: all)
#
# train and collect are the sim-to-sim suite's (they resume); run is this matrix; publish writes the board and
# its findings (every paired comparison, benchmarks/suites/findings.py).
set -euo pipefail
cd "$(dirname "$0")/../.."
export HF_HUB_OFFLINE=1 HF_HOME="$PWD/.cache/huggingface" OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
FB=.venv/bin/failbench
OUT=runs/v2-sim2sim  # the matrix names its store relative to itself: ../../runs/v2-sim2sim/store
BOARD=leaderboards/v2-sim2sim-ablations

stage_train() { bash benchmarks/suites/v2-sim2sim.sh train; }
stage_collect() { bash benchmarks/suites/v2-sim2sim.sh collect; }
stage_run() { $FB run benchmarks/suites/v2-sim2sim-ablations.toml --out "$OUT/ablations" --workers 2; }
stage_publish() {
  $FB publish "$OUT/ablations" --out "$BOARD" --name "failbench v2: Tri-Info's triplet against all eight, sim-to-sim" \
    --notes benchmarks/suites/v2-sim2sim-ablations.md
  .venv/bin/python benchmarks/suites/findings.py "$OUT/ablations" > "$BOARD/findings.md"
}

SUITE_STAGE=${1:-all} source benchmarks/suites/stages.sh
