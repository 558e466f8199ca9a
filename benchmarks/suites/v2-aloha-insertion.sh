#!/usr/bin/env bash
# failbench v2, the ALOHA insertion suite (G2): gym-aloha's bimanual insertion, generated with failbench's own
# commands.
#
#   bash benchmarks/suites/v2-aloha-insertion.sh [train|collect|run|publish|all]   (default: all)
#
# Every stage resumes (a finished checkpoint is skipped, collect and run skip what is stored). Sources, each
# episode run to its full length (--full-length: success at any step), natural episodes only, no injection:
#   scripted-noisy, aloha:insertion: the scripted expert with Gaussian noise N(0, 0.005^2) on its normalised joint
#                   targets (measured over 40 episodes, seeds 10000-10039: noise 0.005 45%, 0.01 0%); its
#                   embeddings are the raw state; 300 episodes of 400 steps at 50 Hz.
#   act, aloha:insertion: LeRobot ACT (state mode) trained on 50 scripted demonstrations for FIRST_STEPS steps,
#                   then continued (train-policy --continue-from) to ACT_STEPS in all, queried every step with
#                   temporal ensembling; 300 episodes of 400 steps, in a store of their own (store-act).
# Run data: runs/v2-aloha-insertion/ (ckpt, store, store-act, run; FAILBENCH_V2_ALOHA_INSERTION_OUT moves it, and then the
# matrix's [stores] entry must move with it); the board: leaderboards/v2-aloha-insertion/.
set -euo pipefail
cd "$(dirname "$0")/../.."
export HF_HUB_OFFLINE=1 HF_HOME="$PWD/.cache/huggingface" OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 MUJOCO_GL=egl
FB=.venv/bin/failbench
OUT=${FAILBENCH_V2_ALOHA_INSERTION_OUT:-runs/v2-aloha-insertion}
STORE=$OUT/store
STORE_ACT=$OUT/store-act
FIRST_STEPS=12000
ACT_STEPS=20000
ACT=$OUT/ckpt/act-insertion-$ACT_STEPS

train() {  # train STEPS [--continue-from CKPT]: ACT on 50 expert demos, on one core, into act-insertion-STEPS
  local folder=$OUT/ckpt/act-insertion-$1 more=$1; shift
  [ -d "$folder" ] && { echo "checkpoint $folder exists, skipped"; return; }
  [ $# -gt 0 ] && more=$((more - FIRST_STEPS))
  $FB train-policy --policy lerobot-act --env aloha:insertion --demos 50 --steps "$more" --out "$folder" "$@"
}
stage_train() {  # the published continuation ran from a checkpoint that saved no optimizer state: a fresh one
  train $FIRST_STEPS
  train $ACT_STEPS --continue-from "$OUT/ckpt/act-insertion-$FIRST_STEPS" --reset-optimizer
}
noisy_expert() {  # noisy_expert EPISODES SEED, on one core
  $FB collect --env aloha:insertion --policy scripted --option noise=0.005 --name scripted-noisy \
    --episodes "$1" --seed "$2" --inject none --max-steps 400 --full-length --workers 1 --out "$STORE"
}
act() {  # act EPISODES SEED, on one core
  $FB collect --env aloha:insertion --policy "lerobot-act:$ACT" --name act \
    --episodes "$1" --seed "$2" --inject none --max-steps 400 --full-length --workers 1 --out "$STORE_ACT"
}
stage_collect() {  # two lanes of one core each
  { noisy_expert 150 0; act 150 0; } & local first=$!
  { noisy_expert 150 150; act 150 150; } & local second=$!
  wait $first; wait $second
}
stage_run() { $FB run benchmarks/suites/v2-aloha-insertion.toml --out "$OUT/run" --workers 2; }
stage_publish() {
  $FB publish "$OUT/run" --out leaderboards/v2-aloha-insertion --name "failbench v2: ALOHA insertion" \
    --notes benchmarks/suites/v2-aloha-insertion.md
}

SUITE_STAGE=${1:-all} source benchmarks/suites/stages.sh
