#!/usr/bin/env bash
# failbench v2, Tri-Info's ablations out of distribution (G2): the triplet against all eight metrics, its
# window and k sweeps, and GRU against LogReg per metric, PyBullet -> ManiSkill for the ACT and the noisy expert
# (benchmarks/suites/v2-sim2sim-ablations.toml), on the sim-to-sim suite's store.
#
#   bash benchmarks/suites/v2-sim2sim-ablations.sh [train|collect|run|publish|all]   (default: all)
#
# The stages are benchmarks/suites/ablation_stages.sh's: train and collect are the sim-to-sim suite's, run goes
# into runs/v2-sim2sim/ablations, publish writes leaderboards/v2-sim2sim-ablations/ with its findings.md.
set -euo pipefail
cd "$(dirname "$0")/../.."
BASE=v2-sim2sim NAME=v2-sim2sim-ablations TITLE="failbench v2: Tri-Info's ablations out of distribution, sim-to-sim" \
  OUT=runs/v2-sim2sim SUITE_STAGE=${1:-all} source benchmarks/suites/ablation_stages.sh
