#!/usr/bin/env bash
# Two long-horizon scripted sources shaped like the team's held-out check (a scripted Panda expert with noise
# and injected failures, 160 steps in PyBullet and 90 in ManiSkill PickCube, raw state and action as the
# embeddings), for the floor study (leaderboards/v1/floor-study):
#
#   bash benchmarks/suites/long_horizon.sh            # collect runs/long-horizon/{pb,ms} (about 5 minutes)
#   OMP_NUM_THREADS=1 .venv/bin/python benchmarks/suites/floor_study.py benchmarks/suites/long-horizon.toml ...
#
# PyBullet pick: 150 natural episodes (all succeed at noise 0.25 with 160 steps), then 50 each of freeze,
# drift and drop and 60 each of drop, drift and knock (injections the expert often recovers from at this
# horizon, hence the second batch). ManiSkill PickCube: 150 natural, 50 each of freeze, drift and drop.
# Resumable like every collection: rerun to continue.
set -euo pipefail
cd "$(dirname "$0")/../.."
export HF_HUB_OFFLINE=1 HF_HOME="$PWD/.cache/huggingface" MS_SKIP_ASSET_DOWNLOAD_PROMPT=1 OMP_NUM_THREADS=1
OUT=${FAILBENCH_LONG_OUT:-runs/long-horizon}
mkdir -p "$OUT"
collect() {  # collect STORE ENV STEPS EPISODES MODES SEED
  .venv/bin/failbench collect --env "$2" --policy scripted --option noise=0.25 --name scripted-noisy --full-length \
    --max-steps "$3" --workers 1 --out "$OUT/$1" --episodes "$4" --inject "$5" --seed "$6"
}
(
  collect pb pybullet:pick_cube 160 150 none 0
  collect pb pybullet:pick_cube 160 50 freeze,drift,drop 1000
  collect pb pybullet:pick_cube 160 60 drop,drift,knock 2000
) > "$OUT.pb.log" 2>&1 &
(
  collect ms maniskill:PickCube-v1 90 150 none 0
  collect ms maniskill:PickCube-v1 90 50 freeze,drift,drop 1000
) > "$OUT.ms.log" 2>&1
wait
tail -n 2 "$OUT.pb.log" "$OUT.ms.log"
