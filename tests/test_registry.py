"""Registries: third-party distributions found through entry points, broken and clashing plugins, laziness."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from sklearn.metrics import roc_auc_score

import harness
from harness.data import Rollout, RolloutSet, RolloutStore
from harness.data.synthetic import make_synthetic_rollouts
from harness.errors import DuplicatePluginError, PluginUnavailableError, UnknownPluginError
from harness.plugins import PluginSpec
from harness.provenance import default_code, source_hash
from harness.registry import Registry
from harness.testing import check_detector

DISTS = Path(__file__).parent / "plugin_dists"
FAILBENCH = Path(sys.executable).parent / "failbench"


@pytest.fixture(scope="session")
def installed(tmp_path_factory) -> dict[str, Path]:
    """Each tiny distribution, pip-installed into its own target folder."""
    root = tmp_path_factory.mktemp("plugin-site")
    targets = {}
    for name in ("toy", "broken", "clash", "example"):
        targets[name] = root / name
        subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--disable-pip-version-check",
                        "--no-deps", "--no-build-isolation", "--no-index", "--target", str(targets[name]),
                        str(DISTS / name)], check=True, capture_output=True)
    return targets


def _registry_with(monkeypatch, installed, *names) -> Registry:
    for name in names:
        monkeypatch.syspath_prepend(str(installed[name]))
    return Registry()


def test_third_party_plugins_are_discovered_and_made(monkeypatch, installed):
    registry = _registry_with(monkeypatch, installed, "toy")
    assert "toy-distance" in registry.ids("detectors")
    assert "toy:line" in registry.ids("envs")
    assert {"toy-policy", "toy-needs-missing"} <= set(registry.ids("policies"))
    entry = registry.entry("detectors", "toy-distance")
    assert entry.status == "ok" and entry.spec.requires == ("action_emb",)
    assert "failbench-toy-plugin 0.1.0" in entry.source

    env = registry.make("envs", "toy:line", seed=3)
    policy = registry.make("policies", "toy-policy", gain=3.0)
    obs, info = env.reset(seed=3)
    policy.reset(seed=3)
    actions, states, embeddings = [], [], []
    done = False
    while not done:
        actions.append(policy.act(obs))
        record = policy.last_record()
        states.append(record.state_emb)
        embeddings.append(record.action_emb)
        obs, _, terminated, truncated, info = env.step(actions[-1])
        done = terminated or truncated
    assert info["success"]
    rollout = Rollout(episode_id="line-0", policy="toy-policy", env="toy:line", task="line", domain="sim/toy", seed=3,
                      success=info["success"], actions=np.array(actions), state_emb=np.array(states),
                      action_emb=np.array(embeddings))
    detector = registry.make("detectors", "toy-distance", cumulative=False).fit(RolloutSet([rollout]))
    assert detector.score(RolloutSet([rollout]))[0].shape == (rollout.length,)


def test_third_party_detector_passes_conformance(monkeypatch, installed):
    registry = _registry_with(monkeypatch, installed, "toy")
    detector_class = registry.resolve("detectors", "toy-distance")
    passed = check_detector(detector_class)  # it declares no capability: the checks every detector runs
    assert passed[:2] == ["check_requires_declared", "check_capabilities_declared"] and len(passed) == 9


def test_readme_example_plugin_installs_registers_and_conforms(monkeypatch, installed):
    """The README's detector-plugin example is this package, file for file, and it works once pip-installed."""
    readme = (Path(__file__).parents[1] / "README.md").read_text()
    for path in ("pyproject.toml", "failbench_example/plugin.py", "failbench_example/detector.py",
                 "failbench_example/report.py"):
        assert (DISTS / "example" / path).read_text().strip() in readme, f"README's copy of {path} is stale"
    registry = _registry_with(monkeypatch, installed, "example")
    entry = registry.entry("detectors", "embedding-jerk")
    assert entry.status == "ok" and "failbench-example 0.1.0" in entry.source
    passed = check_detector(registry.resolve("detectors", "embedding-jerk"))  # each declared capability checked
    assert passed[-4:] == ["check_signals", "check_diagnosis", "check_persistence", "check_fits_on_successes_only"]
    assert registry.entry("report_sections", "embedding-jerk-smoothing").status == "ok"
    rollouts = make_synthetic_rollouts(60, seed=0)
    train, test = rollouts.split((0.5, 0.5), seed=0)
    detector = registry.make("detectors", "embedding-jerk").fit(train)
    scores = [score.max() for score in detector.score(test)]
    assert roc_auc_score(test.labels(), scores) > 0.7


def test_broken_plugin_is_listed_and_others_still_work(monkeypatch, installed):
    registry = _registry_with(monkeypatch, installed, "toy", "broken")
    [broken] = registry.broken()
    assert "failbench-broken-plugin 0.1.0" in broken.source and "libimaginary" in broken.error
    assert registry.make("detectors", "toy-distance").cumulative is True


def test_duplicate_id_names_both_sources(monkeypatch, installed):
    registry = _registry_with(monkeypatch, installed, "toy", "clash")
    assert "toy-distance" not in registry.ids("detectors")
    with pytest.raises(DuplicatePluginError) as caught:
        registry.make("detectors", "toy-distance")
    assert "failbench-toy-plugin 0.1.0" in str(caught.value) and "failbench-clash-plugin 0.2.0" in str(caught.value)
    assert next(e for e in registry.entries("detectors") if e.id == "toy-distance").status == "conflict"


def test_missing_dependency_is_reported_without_importing(monkeypatch, installed):
    registry = _registry_with(monkeypatch, installed, "toy")
    entry = next(e for e in registry.entries("policies") if e.id == "toy-needs-missing")
    assert entry.status == "missing: a_module_that_is_not_installed"
    with pytest.raises(PluginUnavailableError, match="needs a_module_that_is_not_installed"):
        registry.make("policies", "toy-needs-missing")


def test_unknown_id_suggests_close_matches(monkeypatch, installed):
    registry = _registry_with(monkeypatch, installed, "toy")
    with pytest.raises(UnknownPluginError, match="Did you mean 'toy-distance'"):
        registry.make("detectors", "toy-distanse")
    with pytest.raises(ValueError, match="unknown registry kind"):
        registry.ids("robots")


def test_programmatic_register_like_gymnasium():
    registry = Registry(entry_point_group=None)
    registry.register("detectors", PluginSpec("mine", "failbench_not_a_module:Thing"))
    with pytest.raises(DuplicatePluginError, match="registered twice"):
        registry.register("detectors", PluginSpec("mine", "other:Thing"))
    with pytest.raises(PluginUnavailableError, match="failed to import failbench_not_a_module:Thing"):
        registry.make("detectors", "mine")
    assert registry.entries("detectors")[0].status == "broken"


def test_harness_entry_points_make_a_registered_detector(monkeypatch, installed):
    monkeypatch.syspath_prepend(str(installed["toy"]))
    import failbench_toy_impl

    monkeypatch.setattr("harness.registry._default", None)
    harness.register("detectors", "toy-registered-here", failbench_toy_impl.DistanceToSuccess,
                     requires=("action_emb",))
    assert "toy-registered-here" in harness.registered("detectors")
    assert isinstance(harness.make_detector("toy-registered-here"), failbench_toy_impl.DistanceToSuccess)
    check_detector("toy-registered-here")


def test_train_policy_dispatches_to_the_trainer_its_plugin_declares(monkeypatch, tmp_path):
    from typer.testing import CliRunner

    from harness.cli import app

    monkeypatch.setattr("harness.registry._default", None)
    calls = []

    def trainer(policy_id, env_id, out, **options):
        calls.append((policy_id, env_id, out, options))
        return "trained"

    harness.register("policies", "trainable-here", "plugins.policies.scripted:ScriptedPolicy", trainer=trainer)
    assert harness.train_policy("trainable-here", "toy:line", tmp_path / "ckpt", steps=3) == "trained"
    assert calls == [("trainable-here", "toy:line", tmp_path / "ckpt", {"steps": 3})]
    with pytest.raises(PluginUnavailableError, match=r"policy 'scripted' .* declares no trainer; policies that "
                                                     r"train here: lerobot-act, lerobot-diffusion, trainable-here"):
        harness.train_policy("scripted", "pybullet:pick_cube", tmp_path / "other")
    result = CliRunner().invoke(app, ["train-policy", "--policy", "scripted", "--env", "pybullet:pick_cube",
                                      "--out", str(tmp_path / "cli")], terminal_width=200)
    assert result.exit_code == 2 and "declares no trainer" in result.output and not (tmp_path / "cli").exists()


def _run(args, installed, *names, code=None):
    env = dict(os.environ, COLUMNS="300", PYTHONPATH=os.pathsep.join(str(installed[n]) for n in names))
    command = [str(FAILBENCH), *args] if code is None else [sys.executable, "-c", code]
    return subprocess.run(command, env=env, capture_output=True, text=True, timeout=120)


def test_failbench_list_shows_third_party_and_broken_plugins(installed):
    result = _run(["list"], installed, "toy", "broken")
    assert result.returncode == 0, result.stderr
    output = " ".join(result.stdout.split())
    for expected in ("toy-distance", "toy:line", "toy-policy", "missing: a_module_that_is_not_installed",
                     "broken plugins", "libimaginary"):
        assert expected in output


def test_listing_plugins_imports_no_heavy_dependency(installed):
    code = ("import sys, harness; [harness.registered(k) for k in ('detectors', 'envs', 'policies')]; "
            "import harness.testing, harness.data; "
            "print(sorted(m for m in ('torch', 'numba', 'sapien', 'lerobot', 'mani_skill', 'pybullet', 'mujoco', "
            "'dm_control', 'gym_aloha') if m in sys.modules))")
    result = _run([], installed, "toy", code=code)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"


STALE_MATRIX = """name = "stale"
seeds = [0]
alphas = [0.2]

[stores]
main = "store"

[[protocols]]
name = "id"
kind = "in-domain"
store = "main"
source = { policy = "a" }

[[detectors]]
id = "embedding-jerk"

[[detectors]]
id = "var"
params = { hidden_size = 8, epochs = 2 }
"""


def _negated_example(tmp_path: Path) -> Path:
    """Version 0.2.0 of the example plugin, whose scores are negated, pip-installed into its own folder."""
    source = tmp_path / "example-0.2.0"
    shutil.copytree(DISTS / "example", source, ignore=shutil.ignore_patterns("build", "*.egg-info"))
    pyproject = source / "pyproject.toml"
    pyproject.write_text(pyproject.read_text().replace('version = "0.1.0"', 'version = "0.2.0"'))
    detector = source / "failbench_example" / "detector.py"
    negated = detector.read_text().replace("return [_running_mean(", "return [-_running_mean(")
    assert negated != detector.read_text()
    detector.write_text(negated)
    target = tmp_path / "site-0.2.0"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--disable-pip-version-check", "--no-deps",
                    "--no-build-isolation", "--no-index", "--target", str(target), str(source)], check=True,
                   capture_output=True)
    return target


def _failbench(site: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(site), "COLUMNS": "200"}
    return subprocess.run([str(FAILBENCH), *args], capture_output=True, text=True, env=env, timeout=600)


def _cells(run: Path) -> dict[str, dict]:
    results = [json.loads(path.read_text()) for path in sorted(run.glob("cells/*/result.json"))]
    assert len({r["detector"] for r in results}) == len(results), "one result per detector"
    return {r["detector"]: r for r in results}


def test_a_changed_plugin_reruns_its_cells_and_only_its_cells(tmp_path, installed):
    """The stale-results scenario: plugin 0.1.0 runs, 0.2.0 (negated scores) is installed, the run is repeated."""
    store = RolloutStore(tmp_path / "store", create=True)
    store.extend(make_synthetic_rollouts(60, seed=0, policy="a", length=(30, 40)))
    matrix, run = tmp_path / "matrix.toml", tmp_path / "run"
    matrix.write_text(STALE_MATRIX)
    checked = _failbench(installed["example"], "check", "embedding-jerk")
    assert checked.returncode == 0 and "embedding-jerk passes all 13 conformance checks" in checked.stdout
    first = _failbench(installed["example"], "run", str(matrix), "--out", str(run))
    assert first.returncode == 0, first.stdout + first.stderr
    before = _cells(run)
    # what its declarations buy the plugin: signals stored for the dashboard, its diagnosis in the results
    assert before["embedding-jerk"]["signal_names"] == ["change_z"]
    scores = pd.read_parquet(run / "cells" / before["embedding-jerk"]["cell"] / "scores.parquet")
    assert set(scores["diagnosed_mode"]) <= {"freeze", "unknown"} and scores["signals"].notna().all()
    drawn = _failbench(installed["example"], "dashboard", str(run), "--detector", "embedding-jerk", "--out",
                       str(tmp_path / "dash"))
    assert drawn.returncode == 0 and list((tmp_path / "dash").glob("*.png")), drawn.stdout + drawn.stderr
    auc = before["var"]["metrics"]["0.2"]
    assert f"{auc['auc']:.3f} [{auc['auc_ci'][0]:.3f}, {auc['auc_ci'][1]:.3f}]" in first.stdout  # the AUC table
    assert before["embedding-jerk"]["provenance"]["plugin"]["version"] == "0.1.0"
    assert before["var"]["provenance"]["plugin"]["distribution"] == "failbench"

    changed = _negated_example(tmp_path)
    second = _failbench(changed, "run", str(matrix), "--out", str(run))
    assert second.returncode == 0, second.stdout + second.stderr
    assert "2 cells: 1 already finished, ran 1 (1 ok)" in second.stdout
    after = _cells(run)  # the 0.1.0 cell is gone, not reported beside the new one
    assert after["var"] == before["var"]
    new, old = after["embedding-jerk"], before["embedding-jerk"]
    assert new["cell"] != old["cell"] and new["provenance"]["plugin"]["version"] == "0.2.0"
    assert new["metrics"]["0.2"]["auc"] != old["metrics"]["0.2"]["auc"]

    forced = _failbench(changed, "run", str(matrix), "--out", str(run), "--rerun", "var")
    assert "2 cells: 1 already finished, ran 1 (1 ok)" in forced.stdout, forced.stdout + forced.stderr
    assert _cells(run)["var"]["cell"] == before["var"]["cell"]
    typo = _failbench(changed, "run", str(matrix), "--out", str(run), "--rerun", "vra")
    assert typo.returncode == 2 and "rerun names ['vra'], which the matrix does not run" in typo.stdout

    published = _failbench(changed, "publish", str(run), "--out", str(tmp_path / "board"))
    assert published.returncode == 0, published.stdout + published.stderr
    board = json.loads((tmp_path / "board" / "leaderboard.json").read_text())
    assert board["plugins"]["failbench-example"] == "0.2.0" and "failbench" in board["plugins"]
    readme = (tmp_path / "board" / "README.md").read_text()
    assert "`failbench-example` 0.2.0" in readme
    # its report section, through the hook: a table of its own on the board, and none of Tri-Info's
    assert "## Embedding jerk: AUC against its smoothing" in readme and "Tri-Info metric sets" not in readme
    assert (tmp_path / "board" / "report" / "embedding_jerk_smoothing.csv").exists()


def test_source_hash_follows_the_code_not_its_location(tmp_path, monkeypatch):
    for copy in ("here", "there"):
        package = tmp_path / copy / "hashed_pkg"
        (package / "inner").mkdir(parents=True)
        (package / "__init__.py").write_text("")
        (package / "inner" / "model.py").write_text("SCALE = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path / "here"))
    here = source_hash(["hashed_pkg"])
    monkeypatch.setattr(sys, "path", [str(tmp_path / "there")] + [p for p in sys.path if "here" not in p])
    assert source_hash(["hashed_pkg"]) == here  # same files elsewhere: same hash
    (tmp_path / "there" / "hashed_pkg" / "inner" / "model.py").write_text("SCALE = -1\n")
    assert source_hash(["hashed_pkg"]) != here  # a submodule edited: another hash
    with pytest.raises(ModuleNotFoundError, match="no_such_module_anywhere"):
        source_hash(["no_such_module_anywhere"])


def test_provenance_names_the_distribution_and_the_declared_code(monkeypatch, installed):
    registry = _registry_with(monkeypatch, installed, "example")
    example = registry.entry("detectors", "embedding-jerk").provenance()
    assert (example.distribution, example.version) == ("failbench-example", "0.1.0")
    assert example.code == source_hash(["failbench_example"])  # the default: the target's package
    builtin = registry.entry("detectors", "var")
    assert builtin.spec.code == ("plugins.detectors.scores",)
    assert builtin.provenance().distribution == "failbench"
    registry.register("detectors", PluginSpec("at-run-time", "plugins.detectors.scores:ActionScoreDetector"))
    runtime = registry.entry("detectors", "at-run-time").provenance()
    assert runtime.distribution is None and runtime.code == source_hash(["plugins.detectors"])
    assert default_code("failbench_toy_impl:Distance") == ("failbench_toy_impl",)
