#!/usr/bin/env bash
# The failbench v1 benchmark, generated with failbench's own commands (`make benchmark-v1` runs this).
#
#   bash benchmarks/suites/v1.sh [train|collect|run|publish|all|check]   (default: all)
#
# `check` runs only v1-g1.toml (tri-info, its floor, safe-mlp, var, oracle, chance and the G1 ablation rows,
# about a quarter of the cells) into the same run folder and publishes what the folder holds; `run` then resumes
# those cells into the full matrix. `publish` publishes every finished cell of the folder, whichever
# matrix ran it.
#
# Every stage is resumable: a finished checkpoint folder is skipped (train-policy writes it atomically),
# `failbench collect` and `failbench run` skip what is already stored, so after a crash, a kill or the
# end of a session the same command goes on where it stopped, as long as runs/v1 is kept (it is not
# tracked). Outputs: runs/v1/ (checkpoints, the rollout store, the run) and leaderboards/v1/.
#
# Sources (policy, simulator, task), 150 episodes each: 90 with no injection (natural failures) and
# 20 each with freeze, drift and a task-specific third mode (knock; drop on pick). Episodes run to the
# task's 50-step limit (--full-length): the label is success at any step, and every rollout has the
# same length, so no detector can read the outcome from an episode's length.
#   act, diffusion:   LeRobot ACT (600 steps) and Diffusion Policy (1,500 steps), 50 expert demos,
#                     on push and pull, ManiSkill and PyBullet. Embeddings are per step: ACT is queried
#                     every step with temporal ensembling (the ACT paper's evaluation setting), Diffusion
#                     encodes every step's observation and denoises once per 8-step call;
#   scripted-noisy:   the scripted expert with action noise 0.25 on pick and 0.6 on push.
set -euo pipefail
cd "$(dirname "$0")/../.."
export HF_HUB_OFFLINE=1 HF_HOME="$PWD/.cache/huggingface" MS_SKIP_ASSET_DOWNLOAD_PROMPT=1
FB=.venv/bin/failbench
OUT=${FAILBENCH_V1_OUT:-runs/v1}
STORE=$OUT/store
NATURAL=90
PER_MODE=20
declare -A ENV=([ms-pick]=maniskill:PickCube-v1 [ms-push]=maniskill:PushCube-v1 [ms-pull]=maniskill:PullCube-v1
                [pb-pick]=pybullet:pick_cube [pb-push]=pybullet:push_cube [pb-pull]=pybullet:pull_cube)

train() {  # train NAME POLICY SIM-TASK STEPS: one checkpoint from 50 expert demos; skipped when it exists
  local ckpt=$OUT/ckpt/$1
  [ -d "$ckpt" ] && { echo "checkpoint $ckpt exists, skipped"; return; }
  $FB train-policy --policy "$2" --env "${ENV[$3]}" --demos 50 --steps "$4" --out "$ckpt"
}

collect() {  # collect NAME SIM-TASK SECOND-MODE POLICY-ARGS...: one source's 150 full-length episodes
  local name=$1 env=${ENV[$2]} second=$3
  shift 3
  tolerate_errored $FB collect --env "$env" "$@" --name "$name" --full-length --workers 1 --out "$STORE" \
    --episodes $NATURAL --inject none
  tolerate_errored $FB collect --env "$env" "$@" --name "$name" --full-length --workers 1 --out "$STORE" \
    --episodes $PER_MODE --inject "freeze,drift,$second"
}

tolerate_errored() {  # collect exits 1 when episodes errored (a simulator crash): they are retried on a rerun
  local rc=0
  "$@" || rc=$?
  if [ $rc -eq 1 ]; then echo "some episodes errored; run this script again to retry them"; return 0; fi
  return $rc
}

learned() {  # learned act|diffusion SIM-TASK: collect one learned source from its checkpoint
  collect "$1" "$2" knock --policy "lerobot-$1:$OUT/ckpt/${1:0:3}-$2"
}

stage_train_collect() {
  # Two lanes of one core each: torch with one thread per process (two threads each would oversubscribe
  # the two cores and train about 3x slower). Each source is collected by one lane only.
  export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
  local tasks=(ms-push pb-push ms-pull pb-pull)
  (
    for source in "${tasks[@]}"; do train "act-$source" lerobot-act "$source" 600; done
    for source in "${tasks[@]}"; do learned act "$source"; done
    for sim in ms pb; do
      collect scripted-noisy "$sim-pick" drop --policy scripted --option noise=0.25
      collect scripted-noisy "$sim-push" knock --policy scripted --option noise=0.6
    done
    learned diffusion pb-push
    learned diffusion pb-pull
  ) > "$OUT/lane-1.log" 2>&1 &
  local first=$!
  (
    for source in "${tasks[@]}"; do train "dif-$source" lerobot-diffusion "$source" 1500; done
    learned diffusion ms-push
    learned diffusion ms-pull
  ) > "$OUT/lane-2.log" 2>&1 &
  local second=$!
  echo "training and collecting in two lanes; logs: $OUT/lane-1.log, $OUT/lane-2.log"
  wait $first && wait $second
  $FB inspect "$STORE"
}

stage_run() {  # run MATRIX: its cells two at a time, one torch thread each
  OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 $FB run "$1" --out "$OUT/run" --workers 2
}

stage_publish() {  # publish writes the report into the board (report/)
  $FB publish "$OUT/run" --out leaderboards/v1 --name "failbench v1" --notes benchmarks/suites/v1.md
  $FB dashboard "$OUT/run" --detector tri-info --protocol "id: act ManiSkill" --seed 0 --gallery 6 \
    --out leaderboards/v1/dashboards/id-act-maniskill
  $FB dashboard "$OUT/run" --detector tri-info --protocol "act: ManiSkill -> PyBullet" --seed 0 --gallery 6 \
    --out leaderboards/v1/dashboards/act-maniskill-to-pybullet
}

mkdir -p "$OUT"
case "${1:-all}" in
  train|collect) stage_train_collect ;;
  run) stage_run benchmarks/suites/v1.toml ;;
  check) stage_run benchmarks/suites/v1-g1.toml; stage_publish ;;
  publish) stage_publish ;;
  all) stage_train_collect; stage_run benchmarks/suites/v1.toml; stage_publish ;;
  *) echo "usage: $0 [train|collect|run|publish|all|check]" >&2; exit 2 ;;
esac
