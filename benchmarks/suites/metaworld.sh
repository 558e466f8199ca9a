#!/usr/bin/env bash
# The failbench Meta-World unseen-task benchmark (G3), generated with failbench's own commands.
#
#   bash benchmarks/suites/metaworld.sh [train|collect|run|publish|all]   (default: all)
#
# Every stage is resumable (a finished checkpoint is skipped, collect and run skip what is stored), so after
# a crash or the end of a session the same command goes on, as long as runs/metaworld is kept (not tracked).
# Outputs: runs/metaworld/ (checkpoint, rollout store, run) and leaderboards/metaworld/.
#
# Tasks: ML10, Meta-World's own split: ten training tasks (the policy's seen tasks) and five test tasks.
# Sources, 30 episodes per task on all 15 tasks, no injection (natural failures only), 200 steps each
# (--full-length: the label is success at any step and every rollout has the same length):
#   act-ml10:       one LeRobot ACT (dim_model 128) trained on 20 expert demos of each ML10 training task,
#                   conditioned on the task through env_state's one-hot, 4,000 steps; queried every step with
#                   temporal ensembling. On the five test tasks it meets a one-hot it never saw.
#   scripted-noisy: Meta-World's scripted experts with action noise 1.0 (the policy-free baseline source).
set -euo pipefail
cd "$(dirname "$0")/../.."
export HF_HUB_OFFLINE=1 HF_HOME="$PWD/.cache/huggingface"
FB=.venv/bin/failbench
OUT=${FAILBENCH_METAWORLD_OUT:-runs/metaworld}
STORE=$OUT/store
EPISODES=30
STEPS=200
TRAIN=(reach-v3 push-v3 pick-place-v3 door-open-v3 drawer-close-v3 button-press-topdown-v3 peg-insert-side-v3
       window-open-v3 sweep-v3 basketball-v3)
TEST=(drawer-open-v3 door-close-v3 shelf-place-v3 sweep-into-v3 lever-pull-v3)

stage_train() {
  local ckpt=$OUT/ckpt/act-ml10 envs=()
  [ -d "$ckpt" ] && { echo "checkpoint $ckpt exists, skipped"; return; }
  for task in "${TRAIN[@]}"; do envs+=(--env "metaworld:$task"); done
  OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 $FB train-policy --policy lerobot-act "${envs[@]}" --demos 20 --steps 4000 \
    --set dim_model=128 --set dim_feedforward=512 --out "$ckpt"
}

collect() {  # collect NAME POLICY-ARGS...: one source, every ML10 task
  local name=$1 rc
  shift
  for task in "${TRAIN[@]}" "${TEST[@]}"; do
    rc=0
    $FB collect --env "metaworld:$task" "$@" --name "$name" --full-length --max-steps $STEPS --workers 1 \
      --out "$STORE" --episodes $EPISODES --inject none || rc=$?
    # collect exits 1 when episodes errored (a simulator crash): they are retried on a rerun
    if [ $rc -eq 1 ]; then echo "some episodes errored; run this script again to retry them"
    elif [ $rc -ne 0 ]; then return $rc; fi
  done
}

stage_collect() {  # two lanes of one core each
  export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
  collect act-ml10 --policy "lerobot-act:$OUT/ckpt/act-ml10" > "$OUT/collect-act.log" 2>&1 &
  local act=$!
  collect scripted-noisy --policy scripted --option noise=1.0 > "$OUT/collect-scripted.log" 2>&1
  wait $act
  $FB inspect "$STORE"
}

stage_run() {
  OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 $FB run benchmarks/suites/metaworld.toml --out "$OUT/run" --workers 2
}

stage_publish() {
  .venv/bin/python benchmarks/suites/natural_success.py "$STORE" --out leaderboards/metaworld/natural-success.md
  $FB publish "$OUT/run" --out leaderboards/metaworld --name "failbench Meta-World unseen-task" \
    --notes benchmarks/suites/metaworld.md
}

SUITE_STAGE=${1:-all} source benchmarks/suites/stages.sh
