#!/usr/bin/env bash
# failbench v2, the ALOHA insertion Diffusion suite (G2): LeRobot Diffusion Policy on gym-aloha's bimanual
# insertion, generated with failbench's own commands. Status: the checkpoint this recipe trains is below the
# 40-90% band (benchmarks/suites/v2-aloha-insertion-diffusion.md), so the suite has no board yet; only its train
# stage has been run.
#
#   bash benchmarks/suites/v2-aloha-insertion-diffusion.sh [train|collect|run|publish|all]   (default: all)
#
# Every stage resumes (a finished checkpoint is skipped, collect and run skip what is stored). The source, each
# episode run to its full length (--full-length: success at any step), natural episodes only, no injection:
#   diffusion, aloha:insertion: LeRobot Diffusion Policy (state mode: the 14 joints and the peg's and socket's
#                   poses), trained for DP_STEPS steps on DEMOS scripted demonstrations recorded under
#                   executed-action noise (--demo-noise NOISE --demo-noise-steps NOISE_STEPS: the insertion ACT's
#                   demonstrations), then continued EMA_ROUNDS times by EMA_STEPS steps keeping the weights'
#                   moving average (--ema-decay EMA), which the checkpoint holds; 8 steps executed per call, 16
#                   sampled chunks per call; 300 episodes of 400 steps at 50 Hz.
# Run data: runs/v2-aloha-insertion-diffusion/ (ckpt, store, run; FAILBENCH_V2_ALOHA_INSERTION_DIFFUSION_OUT moves
# it, and then the matrix's [stores] entry must move with it); the board: leaderboards/v2-aloha-insertion-diffusion/.
set -euo pipefail
cd "$(dirname "$0")/../.."
export HF_HUB_OFFLINE=1 HF_HOME="$PWD/.cache/huggingface" OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 MUJOCO_GL=egl
FB=.venv/bin/failbench
OUT=${FAILBENCH_V2_ALOHA_INSERTION_DIFFUSION_OUT:-runs/v2-aloha-insertion-diffusion}
STORE=$OUT/store
DEMOS=100
DP_STEPS=16000
NOISE=0.005
NOISE_STEPS=5
EMA=0.999
EMA_STEPS=4000
EMA_ROUNDS=2
RECIPE=(--policy lerobot-diffusion --env aloha:insertion --demos $DEMOS --demo-noise $NOISE
        --demo-noise-steps $NOISE_STEPS)
CKPT=diffusion-insertion
source benchmarks/suites/averaged_training.sh

SOURCE=(--env aloha:insertion --policy "lerobot-diffusion:$DP" --name diffusion)
source benchmarks/suites/aloha_collection.sh
stage_run() { $FB run benchmarks/suites/v2-aloha-insertion-diffusion.toml --out "$OUT/run" --workers 2; }
stage_publish() {
  $FB publish "$OUT/run" --out leaderboards/v2-aloha-insertion-diffusion \
    --name "failbench v2: Diffusion Policy on ALOHA insertion" \
    --notes benchmarks/suites/v2-aloha-insertion-diffusion.md
}

SUITE_STAGE=${1:-all} source benchmarks/suites/stages.sh
