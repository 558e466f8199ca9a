"""The Meta-World v3 task names and Meta-World's own task splits, without importing Meta-World.

Kept as plain data so that the catalogue (:mod:`plugins.envs.tasks`) and
``failbench list`` stay cheap; ``tests/test_envs_metaworld.py`` checks these
lists against the installed ``metaworld`` package, so they cannot drift from it.
Names carry Meta-World's version suffix (``pick-place-v3``).
"""

from __future__ import annotations

#: All 50 tasks (MT50), in Meta-World's order; a task's index here is its one-hot position in ``env_state``.
TASK_NAMES: tuple[str, ...] = (
    "assembly-v3", "basketball-v3", "bin-picking-v3", "box-close-v3", "button-press-topdown-v3",
    "button-press-topdown-wall-v3", "button-press-v3", "button-press-wall-v3", "coffee-button-v3",
    "coffee-pull-v3", "coffee-push-v3", "dial-turn-v3", "disassemble-v3", "door-close-v3", "door-lock-v3",
    "door-open-v3", "door-unlock-v3", "hand-insert-v3", "drawer-close-v3", "drawer-open-v3", "faucet-open-v3",
    "faucet-close-v3", "hammer-v3", "handle-press-side-v3", "handle-press-v3", "handle-pull-side-v3",
    "handle-pull-v3", "lever-pull-v3", "pick-place-wall-v3", "pick-out-of-hole-v3", "pick-place-v3",
    "plate-slide-v3", "plate-slide-side-v3", "plate-slide-back-v3", "plate-slide-back-side-v3",
    "peg-insert-side-v3", "peg-unplug-side-v3", "soccer-v3", "stick-push-v3", "stick-pull-v3", "push-v3",
    "push-wall-v3", "push-back-v3", "reach-v3", "reach-wall-v3", "shelf-place-v3", "sweep-into-v3", "sweep-v3",
    "window-open-v3", "window-close-v3",
)

#: Meta-World's ML10 split: ten training tasks and five held-out test tasks (failbench's multitask policy).
ML10_TRAIN: tuple[str, ...] = (
    "reach-v3", "push-v3", "pick-place-v3", "door-open-v3", "drawer-close-v3", "button-press-topdown-v3",
    "peg-insert-side-v3", "window-open-v3", "sweep-v3", "basketball-v3",
)
ML10_TEST: tuple[str, ...] = ("drawer-open-v3", "door-close-v3", "shelf-place-v3", "sweep-into-v3", "lever-pull-v3")

#: Meta-World's MT10 task set.
MT10: tuple[str, ...] = (
    "reach-v3", "push-v3", "pick-place-v3", "door-open-v3", "drawer-open-v3", "drawer-close-v3",
    "button-press-topdown-v3", "peg-insert-side-v3", "window-open-v3", "window-close-v3",
)

#: Meta-World's ML45 held-out test tasks (its 45 training tasks are the others).
ML45_TEST: tuple[str, ...] = ("bin-picking-v3", "box-close-v3", "hand-insert-v3", "door-lock-v3", "door-unlock-v3")

#: Meta-World's own episode limit (``max_path_length``), in control steps of 12.5 ms.
MAX_STEPS = 500


def family_name(task: str) -> str:
    """The failbench family of a Meta-World task: ``metaworld/`` and its name without the version suffix
    (``metaworld/pick-place``); the prefix keeps Meta-World's ``push`` apart from the Panda's."""
    return "metaworld/" + task.rsplit("-v", 1)[0]
