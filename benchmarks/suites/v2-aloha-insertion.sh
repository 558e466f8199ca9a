#!/usr/bin/env bash
# failbench v2, the ALOHA insertion suite (G2): gym-aloha's bimanual insertion, generated with failbench's own
# commands.
#
#   bash benchmarks/suites/v2-aloha-insertion.sh [train|collect|run|publish|all]   (default: all)
#
# Every stage resumes (collect and run skip what is stored). The source, each episode run to its full length
# (--full-length: success at any step), natural episodes only, no injection:
#   scripted-noisy, aloha:insertion: the scripted expert with Gaussian noise N(0, 0.005^2) on its normalised joint
#                   targets (measured over 40 episodes, seeds 10000-10039: noise 0.005 45%, 0.01 0%); its
#                   embeddings are the raw state; 300 episodes of 400 steps at 50 Hz.
# LeRobot ACT on insertion is a suite of its own (v2-aloha-insertion-act.sh): the two sources share no protocol.
# Run data: runs/v2-aloha-insertion/ (store, run; FAILBENCH_V2_ALOHA_INSERTION_OUT moves it, and then the matrix's
# [stores] entry must move with it); the board: leaderboards/v2-aloha-insertion/.
set -euo pipefail
cd "$(dirname "$0")/../.."
export HF_HUB_OFFLINE=1 HF_HOME="$PWD/.cache/huggingface" OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 MUJOCO_GL=egl
FB=.venv/bin/failbench
OUT=${FAILBENCH_V2_ALOHA_INSERTION_OUT:-runs/v2-aloha-insertion}
STORE=$OUT/store
stage_train() { echo "v2-aloha-insertion: a policy-free source, nothing to train (ACT: benchmarks/suites/v2-aloha-insertion-act.sh)"; }
SOURCE=(--env aloha:insertion --policy scripted --option noise=0.005 --name scripted-noisy)
source benchmarks/suites/aloha_collection.sh
stage_run() { $FB run benchmarks/suites/v2-aloha-insertion.toml --out "$OUT/run" --workers 2; }
stage_publish() {
  $FB publish "$OUT/run" --out leaderboards/v2-aloha-insertion --name "failbench v2: ALOHA insertion, the noisy expert" \
    --notes benchmarks/suites/v2-aloha-insertion.md
}

SUITE_STAGE=${1:-all} source benchmarks/suites/stages.sh
