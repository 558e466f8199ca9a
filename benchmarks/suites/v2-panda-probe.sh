#!/usr/bin/env bash
# The v2 Panda probe (G2), generated with failbench's own commands.
#
#   bash benchmarks/suites/v2-panda-probe.sh [train|collect|run|publish|all]   (default: all)
#
# Every stage resumes (a finished checkpoint is skipped, collect and run skip what is stored).
# Sources: LeRobot ACT trained as v1 trains it (50 scripted demos, 600 steps, default size) on PyBullet
# push_cube and pull_cube, queried every step with temporal ensembling, run for 160 steps each
# (--max-steps 160 --full-length: success at any step), 300 episodes each, no injection.
# Outputs: runs/v2-probe/ (checkpoints, store, run) and leaderboards/v2-panda-probe/.
set -euo pipefail
cd "$(dirname "$0")/../.."
export HF_HUB_OFFLINE=1 HF_HOME="$PWD/.cache/huggingface" OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
FB=.venv/bin/failbench
OUT=${FAILBENCH_V2_PROBE_OUT:-runs/v2-probe}
STORE=$OUT/store
# v1's checkpoints are the same command's output; reuse them when they are there.
CKPT=${FAILBENCH_V2_PROBE_CKPT:-$([ -d runs/v1/ckpt/act-pb-push ] && echo runs/v1/ckpt || echo "$OUT/ckpt")}

train() {  # train TASK: one ACT from 50 expert demos, as benchmarks/suites/v1.sh trains it
  [ -d "$CKPT/act-pb-$1" ] && { echo "checkpoint $CKPT/act-pb-$1 exists, skipped"; return; }
  $FB train-policy --policy lerobot-act --env "pybullet:$1_cube" --demos 50 --steps 600 --out "$CKPT/act-pb-$1"
}

collect() {  # collect TASK NAME: 300 natural episodes of 160 steps
  $FB collect --env "pybullet:$1_cube" --policy "lerobot-act:$CKPT/act-pb-$1" --name "$2" --episodes 300 \
    --inject none --max-steps 160 --full-length --workers 2 --out "$STORE"
}

stage_train() {  # two lanes of one core each; a failed training fails the stage
  train push & local push=$!
  train pull & local pull=$!
  wait $push; wait $pull
}
stage_collect() { collect push act; collect pull act-pull; }
stage_run() { $FB run benchmarks/suites/v2-panda-probe.toml --out "$OUT/run" --workers 2; }
stage_publish() {
  $FB publish "$OUT/run" --out leaderboards/v2-panda-probe --name "failbench v2 probe: Panda push and pull, 160 steps" \
    --notes benchmarks/suites/v2-panda-probe.md
}

SUITE_STAGE=${1:-all} source benchmarks/suites/stages.sh
