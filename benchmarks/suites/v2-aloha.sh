#!/usr/bin/env bash
# failbench v2, the ALOHA suite (G2), generated with failbench's own commands.
#
#   bash benchmarks/suites/v2-aloha.sh [train|collect|run|publish|all]   (default: all)
#
# Every stage resumes (a finished checkpoint is skipped, collect and run skip what is stored). Source, on
# gym-aloha's transfer_cube, each episode run for 400 steps at 50 Hz (--max-steps 400 --full-length: success
# at any step), natural episodes only, no injection:
#   scripted-noisy: the scripted expert (plan on the first observation, replay the arm joints) with Gaussian
#                   action noise 0.01 (a normalised action unit spans a whole joint range), whose embeddings
#                   are the raw state; 440 episodes (73% success, 119 failures).
# Stage train has nothing to train: LeRobot ACT on the same task, and the protocols that cross it with this
# source and with a Panda ACT, are their own suite (benchmarks/suites/v2-aloha-act.sh).
# Run data: runs/v2-aloha/ (checkpoints, store, run; FAILBENCH_V2_ALOHA_OUT moves it, and then the matrix's
# [stores] entry must move with it); the board: leaderboards/v2-aloha/.
set -euo pipefail
cd "$(dirname "$0")/../.."
export HF_HUB_OFFLINE=1 HF_HOME="$PWD/.cache/huggingface" OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 MUJOCO_GL=egl
FB=.venv/bin/failbench
OUT=${FAILBENCH_V2_ALOHA_OUT:-runs/v2-aloha}
STORE=$OUT/store
STEPS=400

stage_train() { echo "v2-aloha: a policy-free source, nothing to train (ACT: benchmarks/suites/v2-aloha-act.sh)"; }

stage_collect() {  # the noisy expert: seeds 0-299, then 300-439 to reach 100 failures (one core)
  for part in "300 0" "140 300"; do
    set -- $part
    $FB collect --env aloha:transfer_cube --policy scripted --option noise=0.01 --name scripted-noisy \
      --episodes "$1" --seed "$2" --inject none --max-steps $STEPS --full-length --workers 1 --out "$STORE"
  done
}
stage_run() { $FB run benchmarks/suites/v2-aloha.toml --out "$OUT/run" --workers 2; }
stage_publish() {
  $FB publish "$OUT/run" --out leaderboards/v2-aloha --name "failbench v2: ALOHA transfer cube, 400 steps" \
    --notes benchmarks/suites/v2-aloha.md
}

SUITE_STAGE=${1:-all} source benchmarks/suites/stages.sh
