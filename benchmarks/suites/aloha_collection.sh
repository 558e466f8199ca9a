# The collection stage the single-source ALOHA suites share: 300 natural episodes (seeds 0-299) of one source, each
# run all 400 steps (--full-length: success at any step), in two lanes of one core each; collect skips what the
# store holds, so a stopped stage resumes. Source it after setting FB, STORE and the SOURCE array (collect's
# --env, --policy, --name and any --option):
#
#   source benchmarks/suites/aloha_collection.sh   # defines collect_lane EPISODES SEED and stage_collect
collect_lane() {  # on one core
  $FB collect "${SOURCE[@]}" --episodes "$1" --seed "$2" --inject none --max-steps 400 --full-length --workers 1 \
    --out "$STORE"
}
stage_collect() {
  collect_lane 150 0 & local first=$!
  collect_lane 150 150 & local second=$!
  wait $first; wait $second
}
