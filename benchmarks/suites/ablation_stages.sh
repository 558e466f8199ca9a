# The stages an ablation suite shares: a matrix of one detector's variants run on another suite's store. Set
# BASE (the suite whose store it reads), NAME (the suite's own name: its matrix, notes and board are
# benchmarks/suites/NAME.{toml,md} and leaderboards/NAME/), TITLE (the board's title) and OUT (the base
# suite's run data; the matrix names its store relative to itself), then source this from the repository root:
#
#   BASE=v2-panda NAME=v2-panda-ablations TITLE="..." OUT=runs/v2-panda SUITE_STAGE=${1:-all} \
#     source benchmarks/suites/ablation_stages.sh
#
# train and collect are the base suite's own stages (both resume, so after that suite they cost nothing); run
# is this matrix on two workers into OUT/ablations; publish writes leaderboards/NAME/ and, from
# benchmarks/suites/findings.py, its findings.md (the comparisons with their paired intervals).
export HF_HUB_OFFLINE=1 HF_HOME="$PWD/.cache/huggingface" OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
FB=.venv/bin/failbench
BOARD=leaderboards/$NAME

stage_train() { bash "benchmarks/suites/$BASE.sh" train; }
stage_collect() { bash "benchmarks/suites/$BASE.sh" collect; }
stage_run() { $FB run "benchmarks/suites/$NAME.toml" --out "$OUT/ablations" --workers 2; }
stage_publish() {
  $FB publish "$OUT/ablations" --out "$BOARD" --name "$TITLE" --notes "benchmarks/suites/$NAME.md"
  .venv/bin/python benchmarks/suites/findings.py "$OUT/ablations" > "$BOARD/findings.md"
}

source benchmarks/suites/stages.sh
