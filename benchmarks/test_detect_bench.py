"""Speed of the detection pipeline, and of the ACT step it is meant to cost a fraction of.

Run on one core: ``OMP_NUM_THREADS=1 taskset -c 1 .venv/bin/python -m pytest benchmarks/test_detect_bench.py
--benchmark-only`` (the fit group takes about half an hour; ``-k "not fit"`` leaves it out).

* ``monitor-step``: one online step of a fitted tri-info detector at hidden 256: projection, the three
  streaming estimators, the fused members' GRU steps, fusion and the alarm lookup, for each projection (raw
  7-d inputs; PCA and the default VAE of 256-d embeddings, as from ACT) and each fusion that
  ``fusion="select"`` can choose (pinned here, since what the selection picks depends on the data):
  ``late`` (the paper's three GRUs), ``joint`` (one GRU reading the three signals) and ``late+joint``
  (four). Goal (set for the paper's three GRUs): <= 100 us with the VAE, <= 60 us without a projection.
* ``monitor-floor``: the part of a monitor step that no code change removes at these sizes: reading the
  float32 weights it multiplies by (the fused GRUs' recurrent and head matrices, the VAE's encoders; 2.75 MB
  for ``late`` without a projection, 4.35 MB with the VAE) once, through the step's own matrix-vector kernel.
  They exceed a core's L2 cache (1 MB here), so this is the L3 cache's bandwidth; a step's median over
  this floor is what the estimators, the gates and Python add.
* ``act-step``: one ``policy.act(obs)`` of a default-size LeRobot ACT (dim_model 256, chunk 20), queried
  every step with temporal ensembling (the collection default), on PyBullet pick: the reference the
  monitor is compared to (goal: the monitor costs at most a fifth of it).
* ``gru-epoch``: one epoch of the GRU's schedule (the optimiser steps of one pass in batches of whole
  sequences) over 300k steps (1,000 sequences x 300) at hidden 32 and 256, backpropagating through whole
  sequences (the default, one pass) and through 50-step parts (``truncation=50``: a sixth of a pass); and
  the reference, the same epoch through torch's own ``nn.GRU`` and autograd (how SignalGRU trained before
  :mod:`harness.detect.gru_sequence`), at hidden 256.
* ``tri-info-fit``: a default ``tri-info`` fit (VAE at most 2,000 steps, hidden 256, 50 epochs) on 300 rollouts
  x 400 steps of 256-d embeddings (goal: <= 3 minutes on 2 cores), one round.
"""

from __future__ import annotations

import numpy as np
import pytest

import harness
from harness import simd
from harness.data.synthetic import make_synthetic_rollouts
from harness.detect.gru import SignalGRU
from plugins.detectors.info import TriInfoDetector
from plugins.policies.training import train_policy


def _fitted(projection: str, embedding: int, fusion: str) -> tuple[TriInfoDetector, object]:
    train = make_synthetic_rollouts(40, seed=0, length=(200, 300), state_emb_dim=embedding,
                                    action_emb_dim=embedding)
    detector = TriInfoDetector(projection=projection, hidden_size=256, epochs=2, vae_epochs=2,
                               fusion=fusion).fit(train)
    detector.calibrate(make_synthetic_rollouts(40, seed=1, length=(200, 300), state_emb_dim=embedding,
                                               action_emb_dim=embedding, id_prefix="cal"))
    return detector, train[0]


@pytest.mark.benchmark(group="monitor-step")
@pytest.mark.parametrize("fusion", ["late", "joint", "late+joint"])
@pytest.mark.parametrize(("projection", "embedding"), [("none", 7), ("pca", 256), ("vae", 256)])
def test_monitor_step(benchmark, projection, embedding, fusion):
    detector, rollout = _fitted(projection, embedding, fusion)
    assert len(detector.fused_) == {"late": 3, "joint": 1, "late+joint": 4}[fusion]
    monitor = detector.monitor(horizon=rollout.length)
    for t in range(40):
        monitor.step(rollout.state_emb[t], rollout.action_emb[t])
    steps = iter(range(10**9))

    def step():
        t = 40 + next(steps) % (rollout.length - 40)
        return monitor.step(rollout.state_emb[t], rollout.action_emb[t])

    result = benchmark.pedantic(step, rounds=5000, iterations=1, warmup_rounds=100)
    assert np.isfinite(result.score)


def _streamed_weights(detector: TriInfoDetector) -> int:
    """float32 values of the matrices one monitor step reads: the fused GRUs' recurrent and first head layers
    and, with a VAE, the encoders' layers (the decoders are not used online). At hidden 256 they exceed a
    core's L2 cache, so each step streams them from L3."""
    total = 0
    for name in detector.fused_members:
        model = detector.grus_[name].model_
        total += model.gru.weight_hh_l0.numel() + model.head[0].weight.numel()
    for projection in detector.signals_.projections.values():
        if hasattr(projection, "action_model_"):
            encoders = [projection.action_model_.encoder, projection.action_model_.mean,
                        projection.state_model_.branches, projection.state_model_.fuse, projection.state_model_.mean]
            total += sum(p.numel() for module in encoders for p in module.parameters() if p.dim() == 2)
    return total


@pytest.mark.benchmark(group="monitor-floor")
@pytest.mark.parametrize("fusion", ["late", "joint", "late+joint"])
@pytest.mark.parametrize(("projection", "embedding"), [("none", 7), ("vae", 256)])
def test_monitor_weight_floor(benchmark, projection, embedding, fusion):
    """The memory floor of ``monitor-step``: one pass of :func:`harness.simd.matvec` over as many float32
    weights as the step reads, laid out as one matrix (the same product the step's kernels run)."""
    detector, _ = _fitted(projection, embedding, fusion)
    values = _streamed_weights(detector)
    rows = -(-values // 256)
    weights = np.random.default_rng(0).random((rows, 256), dtype=np.float32)
    vector, out = np.ones(256, dtype=np.float32), np.empty(rows, dtype=np.float32)
    benchmark.extra_info["weight_mb"] = round(weights.nbytes / 1e6, 2)
    benchmark.pedantic(simd.matvec, args=(weights, vector, out), rounds=5000, iterations=1, warmup_rounds=100)
    assert np.isclose(out[0], weights[0].sum(dtype=np.float64), rtol=1e-4)


@pytest.mark.benchmark(group="act-step")
def test_act_policy_step(benchmark, tmp_path):
    import torch

    torch.set_num_threads(1)
    env_id = "pybullet:pick_cube"
    train_policy("lerobot-act", env_id, tmp_path / "act", demos=2, steps=1)
    env = harness.make_env(env_id, seed=0, terminate_on_success=False)
    policy = harness.make_policy("lerobot-act", checkpoint=tmp_path / "act", env=env)
    obs, _ = env.reset(seed=0)
    policy.reset(0)
    for _ in range(25):  # past the warm-up of the ensemble
        policy.act(obs)
    action = benchmark.pedantic(lambda: policy.act(obs), rounds=500, iterations=1, warmup_rounds=10)
    assert np.isfinite(action).all()


@pytest.mark.benchmark(group="gru-epoch")
@pytest.mark.parametrize("truncation", [None, 50])
@pytest.mark.parametrize("hidden", [32, 256])
def test_gru_training_epoch_300k_steps(benchmark, hidden, truncation):
    rng = np.random.default_rng(0)
    labels = np.arange(1000) % 2
    sequences = [rng.normal(size=300) + label * np.linspace(0, 1, 300) for label in labels]
    gru = benchmark.pedantic(lambda: SignalGRU(hidden_size=hidden, epochs=1, batch_size=16,
                                               truncation=truncation).fit(sequences, labels),
                             rounds=2, iterations=1)
    assert gru.updates_ == 63 and gru.passes_ == 1


@pytest.mark.benchmark(group="gru-epoch")
def test_reference_torch_gru_training_epoch_300k_steps(benchmark):
    """The same epoch as above at hidden 256 through ``nn.GRU``'s autograd: batches of 16, Adam, dropout."""
    import torch

    from harness.detect.gru import padded_batch

    rng = np.random.default_rng(0)
    labels = torch.as_tensor(np.arange(1000) % 2, dtype=torch.float32)
    sequences = [rng.normal(size=300) + float(label) * np.linspace(0, 1, 300) for label in labels]
    gru = torch.nn.GRU(1, 256, batch_first=True)
    head = torch.nn.Sequential(torch.nn.Linear(256, 128), torch.nn.ReLU(), torch.nn.Dropout(0.1),
                               torch.nn.Linear(128, 1))
    optimizer = torch.optim.Adam([*gru.parameters(), *head.parameters()], lr=1e-3, weight_decay=1e-4)

    def epoch() -> int:
        updates = 0
        for start in range(0, len(sequences), 16):
            inputs, mask = padded_batch([s[:, None] for s in sequences[start:start + 16]], torch.float32)
            logits = head(gru(inputs)[0]).squeeze(-1)
            loss = torch.nn.functional.binary_cross_entropy_with_logits(
                logits, labels[start:start + 16, None].expand_as(logits), weight=mask)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            updates += 1
        return updates

    assert benchmark.pedantic(epoch, rounds=2, iterations=1) == 63


@pytest.mark.benchmark(group="tri-info-fit")
def test_default_tri_info_fit_300_rollouts_of_400_steps(benchmark):
    train = make_synthetic_rollouts(300, seed=0, length=(400, 400), state_emb_dim=256, action_emb_dim=256)
    detector = benchmark.pedantic(lambda: TriInfoDetector().fit(train, seed=0), rounds=1, iterations=1)
    assert detector.fusion == "select" and tuple(detector.grus_) == detector.fused_  # the chosen members, refitted
