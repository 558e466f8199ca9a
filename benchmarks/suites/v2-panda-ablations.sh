#!/usr/bin/env bash
# failbench v2, the Panda suite's Tri-Info ablations (G2): the window sweep, the triplet against all eight
# metrics, and one metric through a GRU against a logistic regression, in-domain on ACT pull, three seeds
# (benchmarks/suites/v2-panda-ablations.toml), on the Panda suite's store.
#
#   bash benchmarks/suites/v2-panda-ablations.sh [train|collect|run|publish|all]   (default: all)
#
# The stages are benchmarks/suites/ablation_stages.sh's: train and collect are the Panda suite's, run goes into
# runs/v2-panda/ablations, publish writes leaderboards/v2-panda-ablations/ with its findings.md.
set -euo pipefail
cd "$(dirname "$0")/../.."
BASE=v2-panda NAME=v2-panda-ablations TITLE="failbench v2: Tri-Info ablations on Panda pull" OUT=runs/v2-panda \
  SUITE_STAGE=${1:-all} source benchmarks/suites/ablation_stages.sh
