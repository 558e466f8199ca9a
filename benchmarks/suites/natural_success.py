"""Natural success per policy and task of a rollout store, with exact 95% intervals, as a Markdown table.

    .venv/bin/python benchmarks/suites/natural_success.py runs/metaworld/store --out leaderboards/metaworld/natural-success.md

Counts only episodes without an injected failure (``failure_mode`` "none" or unset). Tasks of Meta-World's ML10
split are marked as the multitask policy's seen (train) or unseen (test) tasks.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

from harness.atomic import atomic_write_text
from harness.data import RolloutStore
from harness.eval.metrics import binomial_interval
from plugins.envs.metaworld_tasks import ML10_TEST, ML10_TRAIN

SPLIT = {**{task: "ML10 train (seen)" for task in ML10_TRAIN}, **{task: "ML10 test (unseen)" for task in ML10_TEST}}


def natural_success_table(store: Path) -> str:
    """One row per (policy, task): episodes, successes, the rate with its interval, the task's ML10 side."""
    counts: dict[tuple[str, str], list[int]] = defaultdict(lambda: [0, 0])
    for info in RolloutStore(store).infos():
        if info.failure_mode in (None, "none"):
            counts[(info.policy, info.task)][0] += 1
            counts[(info.policy, info.task)][1] += int(info.success)
    rows = ["| policy | task | ML10 side | episodes | successes | success rate [95% CI] |", "|:--|:--|:--|--:|--:|:--|"]
    for (policy, task), (episodes, successes) in sorted(counts.items(), key=lambda item: (
            item[0][0], SPLIT.get(item[0][1], "~"), item[0][1])):
        low, high = binomial_interval(successes, episodes)
        rows.append(f"| {policy} | {task} | {SPLIT.get(task, '–')} | {episodes} | {successes} | "
                    f"{successes / episodes:.2f} [{low:.2f}, {high:.2f}] |")
    return "\n".join(rows) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("store", type=Path)
    parser.add_argument("--out", type=Path, help="Markdown file to write (default: print)")
    args = parser.parse_args()
    table = natural_success_table(args.store)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out, "# Natural success per task\n\n" + table)
    print(table)


if __name__ == "__main__":
    main()
