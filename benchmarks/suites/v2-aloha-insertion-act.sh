#!/usr/bin/env bash
# failbench v2, the ALOHA insertion ACT suite (G2): LeRobot ACT on gym-aloha's bimanual insertion, generated with
# failbench's own commands. The insertion expert is its own suite (v2-aloha-insertion.sh): the two sources share
# no protocol, and together they are over the 2.5-hour budget from nothing.
#
#   bash benchmarks/suites/v2-aloha-insertion-act.sh [train|collect|run|publish|all]   (default: all)
#
# Every stage resumes (a finished checkpoint is skipped, collect and run skip what is stored). The source, each
# episode run to its full length (--full-length: success at any step), natural episodes only, no injection:
#   act, aloha:insertion: LeRobot ACT (state mode) trained for ACT_STEPS steps on two threads on DEMOS scripted
#                   demonstrations recorded under executed-action noise (--demo-noise NOISE --demo-noise-steps
#                   NOISE_STEPS: the expert's commanded actions are recorded, the perturbed ones run), queried
#                   every step with temporal ensembling; 300 episodes of 400 steps at 50 Hz.
# Training uses both cores (TRAIN_THREADS): 1.5x faster than one, and the thread count is part of the recipe,
# because it changes the weights. Run data: runs/v2-aloha-insertion-act/ (ckpt, store, run;
# FAILBENCH_V2_ALOHA_INSERTION_ACT_OUT moves it, and then the matrix's [stores] entry must move with it); the
# board: leaderboards/v2-aloha-insertion-act/.
set -euo pipefail
cd "$(dirname "$0")/../.."
export HF_HUB_OFFLINE=1 HF_HOME="$PWD/.cache/huggingface" OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 MUJOCO_GL=egl
FB=.venv/bin/failbench
OUT=${FAILBENCH_V2_ALOHA_INSERTION_ACT_OUT:-runs/v2-aloha-insertion-act}
STORE=$OUT/store
DEMOS=100
ACT_STEPS=20000
NOISE=0.005
NOISE_STEPS=5
TRAIN_THREADS=2
ACT=$OUT/ckpt/act-insertion-noise$NOISE-$ACT_STEPS

stage_train() {
  [ -d "$ACT" ] && { echo "checkpoint $ACT exists, skipped"; return; }
  OMP_NUM_THREADS=$TRAIN_THREADS MKL_NUM_THREADS=$TRAIN_THREADS $FB train-policy --policy lerobot-act \
    --env aloha:insertion --demos $DEMOS --steps $ACT_STEPS --demo-noise $NOISE \
    --demo-noise-steps $NOISE_STEPS --out "$ACT"
}
SOURCE=(--env aloha:insertion --policy "lerobot-act:$ACT" --name act)
source benchmarks/suites/aloha_collection.sh
stage_run() { $FB run benchmarks/suites/v2-aloha-insertion-act.toml --out "$OUT/run" --workers 2; }
stage_publish() {
  $FB publish "$OUT/run" --out leaderboards/v2-aloha-insertion-act --name "failbench v2: ACT on ALOHA insertion" \
    --notes benchmarks/suites/v2-aloha-insertion-act.md
}

SUITE_STAGE=${1:-all} source benchmarks/suites/stages.sh
