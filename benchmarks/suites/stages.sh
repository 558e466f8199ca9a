# The stage dispatch every suite script shares; source it last, after defining stage_train, stage_collect,
# stage_run and stage_publish and setting OUT:
#
#   SUITE_STAGE=${1:-all} source benchmarks/suites/stages.sh   # from the repository root
mkdir -p "$OUT"
case "${SUITE_STAGE:-all}" in
  train) stage_train ;;
  collect) stage_collect ;;
  run) stage_run ;;
  publish) stage_publish ;;
  all) stage_train; stage_collect; stage_run; stage_publish ;;
  *) echo "usage: $0 [train|collect|run|publish|all]" >&2; exit 2 ;;
esac
