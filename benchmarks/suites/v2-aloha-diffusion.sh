#!/usr/bin/env bash
# failbench v2, the ALOHA Diffusion suite (G2): LeRobot Diffusion Policy on gym-aloha's bimanual transfer_cube,
# generated with failbench's own commands.
#
#   bash benchmarks/suites/v2-aloha-diffusion.sh [train|collect|run|publish|all]   (default: all)
#
# Every stage resumes (a finished checkpoint is skipped, collect and run skip what is stored). Sources, each
# episode run to its full length (--full-length: success at any step), natural episodes only, no injection:
#   diffusion, aloha:transfer_cube: LeRobot Diffusion Policy (state mode: the 14 joints and the cube's pose),
#                   trained for DP_STEPS steps on 50 scripted demonstrations recorded under executed-action
#                   noise (--demo-noise NOISE --demo-noise-steps NOISE_STEPS: the expert's commanded actions
#                   are recorded, the perturbed ones run), then continued EMA_ROUNDS times by EMA_STEPS steps
#                   keeping the weights' moving average (--ema-decay EMA), which the checkpoint holds; 8 steps
#                   executed per call, 16 sampled chunks per call; 300 episodes of 400 steps at 50 Hz.
# Run data: runs/v2-aloha-diffusion/ (ckpt, store, run; FAILBENCH_V2_ALOHA_DIFFUSION_OUT moves it, and then the
# matrix's [stores] entry must move with it); the board: leaderboards/v2-aloha-diffusion/.
set -euo pipefail
cd "$(dirname "$0")/../.."
export HF_HUB_OFFLINE=1 HF_HOME="$PWD/.cache/huggingface" OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 MUJOCO_GL=egl
FB=.venv/bin/failbench
OUT=${FAILBENCH_V2_ALOHA_DIFFUSION_OUT:-runs/v2-aloha-diffusion}
STORE=$OUT/store
DP_STEPS=16000
NOISE=0.015
NOISE_STEPS=10
EMA=0.999
EMA_STEPS=4000
EMA_ROUNDS=2
RECIPE=(--policy lerobot-diffusion --env aloha:transfer_cube --demos 50 --demo-noise $NOISE
        --demo-noise-steps $NOISE_STEPS)
CKPT=diffusion-transfer
source benchmarks/suites/averaged_training.sh

SOURCE=(--env aloha:transfer_cube --policy "lerobot-diffusion:$DP" --name diffusion)
source benchmarks/suites/aloha_collection.sh
stage_run() { $FB run benchmarks/suites/v2-aloha-diffusion.toml --out "$OUT/run" --workers 2; }
stage_publish() {
  $FB publish "$OUT/run" --out leaderboards/v2-aloha-diffusion \
    --name "failbench v2: Diffusion Policy on ALOHA transfer cube" --notes benchmarks/suites/v2-aloha-diffusion.md
}

SUITE_STAGE=${1:-all} source benchmarks/suites/stages.sh
