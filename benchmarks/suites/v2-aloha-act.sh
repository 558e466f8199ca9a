#!/usr/bin/env bash
# failbench v2, the ALOHA ACT suite (G2): the seed paper's own source, generated with failbench's own commands.
#
#   bash benchmarks/suites/v2-aloha-act.sh [train|collect|run|publish|all]   (default: all)
#
# Every stage resumes (a finished checkpoint is skipped, collect and run skip what is stored). Sources, each
# episode run to its full length (--full-length: success at any step), natural episodes only, no injection:
#   act, aloha:transfer_cube: LeRobot ACT (state mode: the 14 joints and the cube's pose) trained on 50 scripted
#                   demonstrations for ALOHA_STEPS steps, queried every step with temporal ensembling (the ACT
#                   paper's evaluation setting); 300 episodes of 400 steps at 50 Hz.
#   scripted-noisy, aloha:transfer_cube: the ALOHA suite's noisy expert (noise 0.01; embeddings = the raw state),
#                   the same 440 episodes (seeds 0-439, 119 failures), the source side of the cross-model protocol.
#   act, pybullet:pull_cube: the Panda suite's ACT recipe on pull (50 demos, 800 steps; 47%), 300 episodes of 160
#                   steps, the source side of the cross-embodiment protocol Panda -> ALOHA.
# Run data: runs/v2-aloha-act/ (checkpoints, store, run; FAILBENCH_V2_ALOHA_ACT_OUT moves it, and then the
# matrix's [stores] entry must move with it); the board: leaderboards/v2-aloha-act/.
set -euo pipefail
cd "$(dirname "$0")/../.."
export HF_HUB_OFFLINE=1 HF_HOME="$PWD/.cache/huggingface" OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 MUJOCO_GL=egl
FB=.venv/bin/failbench
OUT=${FAILBENCH_V2_ALOHA_ACT_OUT:-runs/v2-aloha-act}
STORE=$OUT/store
ALOHA_STEPS=6000
PULL_STEPS=800

train() {  # train ENV STEPS FOLDER: one ACT from 50 expert demos, on one core
  [ -d "$OUT/ckpt/$3" ] && { echo "checkpoint $OUT/ckpt/$3 exists, skipped"; return; }
  $FB train-policy --policy lerobot-act --env "$1" --demos 50 --steps "$2" --out "$OUT/ckpt/$3"
}

collect() {  # collect ENV FOLDER EPISODES SEED MAX-STEPS: natural ACT episodes on one core
  $FB collect --env "$1" --policy "lerobot-act:$OUT/ckpt/$2" --name act --episodes "$3" --seed "$4" \
    --inject none --max-steps "$5" --full-length --workers 1 --out "$STORE"
}

stage_train() {  # two lanes of one core each; a failed lane fails the stage
  train aloha:transfer_cube $ALOHA_STEPS act-transfer & local aloha=$!
  train pybullet:pull_cube $PULL_STEPS act-pb-pull & local pull=$!
  wait $aloha; wait $pull
}
noisy_expert() {  # noisy_expert EPISODES SEED: the ALOHA suite's scripted-noisy source, on one core
  $FB collect --env aloha:transfer_cube --policy scripted --option noise=0.01 --name scripted-noisy \
    --episodes "$1" --seed "$2" --inject none --max-steps 400 --full-length --workers 1 --out "$STORE"
}

stage_collect() {  # two lanes of one core each
  { collect aloha:transfer_cube act-transfer 150 0 400
    collect aloha:transfer_cube act-transfer 150 150 400; } & local first=$!
  { noisy_expert 440 0
    collect pybullet:pull_cube act-pb-pull 300 0 160; } & local second=$!
  wait $first; wait $second
}
stage_run() { $FB run benchmarks/suites/v2-aloha-act.toml --out "$OUT/run" --workers 2; }
stage_publish() {
  $FB publish "$OUT/run" --out leaderboards/v2-aloha-act --name "failbench v2: ACT on ALOHA transfer cube" \
    --notes benchmarks/suites/v2-aloha-act.md
}

SUITE_STAGE=${1:-all} source benchmarks/suites/stages.sh
