"""The suite scripts in benchmarks/suites/ parse and name files that exist; the shared stages (run against a
stand-in ``failbench``) do what their suites' notes say: the averaged training trains each checkpoint once, in
order, each continuing the one before, and the ALOHA collection collects seeds 0-299 in two lanes."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SUITE_SCRIPTS = sorted((ROOT / "benchmarks" / "suites").glob("*.sh"))


@pytest.mark.parametrize("script", SUITE_SCRIPTS, ids=[path.stem for path in SUITE_SCRIPTS])
def test_every_suite_script_parses_and_names_existing_suite_files(script):
    subprocess.run(["bash", "-n", str(script)], check=True)
    named = set(re.findall(r"benchmarks/suites/[\w.-]+\.(?:sh|toml|md|py)", script.read_text()))
    missing = sorted(path for path in named if not (ROOT / path).exists())
    assert not missing, f"{script.name} names files that do not exist: {missing}"


def _stand_in_failbench(tmp_path: Path) -> tuple[Path, Path]:
    """A ``failbench`` that logs each call's arguments (one line a call, each argument ended by a unit separator,
    so word splitting shows; one append a call, as two lanes call at once) and makes its --out folder, as a finished run does."""
    log = tmp_path / "calls.log"
    stand_in = tmp_path / "failbench"
    stand_in.write_text(f'#!/usr/bin/env bash\ncall=$(printf "%s\\037" "$@"); echo "$call" >> {log}\n'
                        'while [ $# -gt 0 ]; do [ "$1" = --out ] && mkdir -p "$2"; shift; done\n')
    stand_in.chmod(0o755)
    return stand_in, log


def _calls(log: Path) -> list[list[str]]:
    """The stand-in's calls, each as its argument list."""
    return [line.split("\037")[:-1] for line in log.read_text().splitlines()]


def test_the_averaged_training_stage_chains_its_rounds_and_skips_finished_checkpoints(tmp_path):
    stand_in, log = _stand_in_failbench(tmp_path)
    stage = ("set -euo pipefail; FB={fb}; OUT={out}; CKPT=dp-task; DP_STEPS=100; EMA=0.99; EMA_STEPS=10; "
             "EMA_ROUNDS=2; RECIPE=(--policy p --env e:t --demos 3); source {shared}; echo \"final $DP\"; "
             "stage_train").format(fb=stand_in, out=tmp_path / "out",
                                   shared=ROOT / "benchmarks" / "suites" / "averaged_training.sh")

    first = subprocess.run(["bash", "-c", stage], check=True, capture_output=True, text=True)
    ckpt = tmp_path / "out" / "ckpt"
    assert f"final {ckpt}/dp-task-120-ema" in first.stdout
    assert _calls(log) == [call.split() for call in [
        f"train-policy --policy p --env e:t --demos 3 --steps 100 --out {ckpt}/dp-task-100",
        f"train-policy --policy p --env e:t --demos 3 --steps 10 --continue-from {ckpt}/dp-task-100 "
        f"--ema-decay 0.99 --out {ckpt}/dp-task-110-ema",
        f"train-policy --policy p --env e:t --demos 3 --steps 10 --continue-from {ckpt}/dp-task-110-ema "
        f"--ema-decay 0.99 --out {ckpt}/dp-task-120-ema",
    ]]

    log.unlink()
    (ckpt / "dp-task-120-ema").rmdir()  # a stage stopped before its last round resumes there
    subprocess.run(["bash", "-c", stage], check=True, capture_output=True, text=True)
    assert _calls(log) == [(f"train-policy --policy p --env e:t --demos 3 --steps 10 --continue-from "
                            f"{ckpt}/dp-task-110-ema --ema-decay 0.99 --out {ckpt}/dp-task-120-ema").split()]


def test_the_aloha_collection_stage_collects_seeds_0_to_299_in_two_lanes_of_its_source(tmp_path):
    stand_in, log = _stand_in_failbench(tmp_path)
    stage = ("set -euo pipefail; FB={fb}; STORE={store}; SOURCE=(--env aloha:insertion --policy 'kind:a ckpt' "
             "--name act); source {shared}; stage_collect").format(
                 fb=stand_in, store=tmp_path / "store", shared=ROOT / "benchmarks" / "suites" / "aloha_collection.sh")
    subprocess.run(["bash", "-c", stage], check=True, capture_output=True, text=True)
    lanes = sorted(_calls(log))  # the policy argument holds a space, so it stays one argument only if quoted
    assert lanes == [["collect", "--env", "aloha:insertion", "--policy", "kind:a ckpt", "--name", "act",
                      *f"--episodes 150 --seed {seed} --inject none --max-steps 400 --full-length --workers 1 "
                       f"--out {tmp_path / 'store'}".split()] for seed in (0, 150)]
