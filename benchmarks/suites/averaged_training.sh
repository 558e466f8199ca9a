# The training stage the Diffusion Policy suites share: DP_STEPS steps from scratch, then EMA_ROUNDS continuations
# of EMA_STEPS steps each that keep the weights' moving average (--ema-decay EMA); every checkpoint is kept, so a
# stopped stage resumes at the first missing one. Source it after setting FB, OUT, CKPT (the checkpoints' name
# stem), DP_STEPS, EMA, EMA_STEPS, EMA_ROUNDS and the RECIPE array (train-policy's --policy, --env and
# demonstration options):
#
#   source benchmarks/suites/averaged_training.sh   # defines averaged ROUND and stage_train; sets DP
averaged() { echo "$OUT/ckpt/$CKPT-$((DP_STEPS + EMA_STEPS * $1))-ema"; }  # the checkpoint after round $1
DP=$(averaged "$EMA_ROUNDS")

stage_train() {  # one core
  local previous=$OUT/ckpt/$CKPT-$DP_STEPS next round
  if [ -d "$previous" ]; then echo "checkpoint $previous exists, skipped"
  else $FB train-policy "${RECIPE[@]}" --steps "$DP_STEPS" --out "$previous"; fi
  for round in $(seq 1 "$EMA_ROUNDS"); do
    next=$(averaged "$round")
    if [ -d "$next" ]; then echo "checkpoint $next exists, skipped"
    else $FB train-policy "${RECIPE[@]}" --steps "$EMA_STEPS" --continue-from "$previous" --ema-decay "$EMA" \
      --out "$next"; fi
    previous=$next
  done
}
