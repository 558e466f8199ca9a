"""SignalGRU: the per-signal sequence classifier of the paper (§3.3, appendix "Failure Detector Training").

A single-layer GRU reads a per-step signal (input dimension 1, or more for
multivariate variants); an MLP head hidden → hidden/2 → 1 with ReLU and
dropout 0.1 gives a logit, and the sigmoid of it is P(failure) at every step.
Every step inherits its trajectory's label; the loss is the per-step binary
cross-entropy averaged over each trajectory's scored steps, then over the
batch (the paper's (1/T)·Σ_t BCE), with padding masked out.

**Unscored steps.** A NaN input step ("no opinion yet", e.g. before the
first full window) is fed as 0, takes no part in the loss, and its output is
NaN; so the GRU starts from the same state for every rollout at its first
scored step, and a rollout with no scored step takes no part in training.

Adam, learning rate 1e-3, weight decay 1e-4, and the optimiser steps of 50
epochs (the paper's) in batches of 16 rollouts, on every training rollout by
default.

**Memory at initialisation** (``memory_horizon``; ``None`` here, torch's
initialisation; Tri-Info sets 40): the chrono initialisation of the update
gate (Tallec & Ollivier, 2018), bias log(u) with u uniform on [1, T − 1], so
that each unit starts keeping its state over 1 + u steps, spread over 2 … T,
where torch's biases near 0 give every unit a memory of about two steps. A
per-step signal whose evidence must be summed over tens of steps then need
not first learn to hold it. On the four in-domain Panda sources of
``leaderboards/v2-panda`` (3 split seeds, only the GRUs refitted;
``leaderboards/v2-panda/floor-study``), T = 40 raised Tri-Info's mean test
AUC on every source: ACT push 0.606 → 0.713 (training AUC 0.626 → 0.735),
ACT pull 0.658 → 0.686, scripted push 0.601 → 0.641, scripted pull 0.583 →
0.584, which puts it above its summary floor's mean on all four (it was
below on ACT push, −0.058 [−0.128, +0.005]); T = 160, the rollouts' length,
helped the ACT sources as much but lost 0.02–0.04 on the scripted ones. It
does not carry over everywhere (``leaderboards/v1/floor-study``, "memory at
initialisation"): on v1's six 50-step sources T = 40 against torch's
initialisation is −0.019 to +0.019 (mean +0.000), and on the long-horizon
scripted sources −0.049 over four seeds on PyBullet 160 (0.743 against 0.792)
and +0.006 on ManiSkill 90; one split seed's AUC moves by up to 0.17 between
two initialisations of the same GRUs. The architecture, loss and schedule stay
the paper's.

**Input weights at initialisation** (``input_init``, an option; ``"torch"``, the
default everywhere): torch draws a GRU's input-to-gate weights U(±1/√hidden),
so at hidden 256 a 1-d signal reaches each unit through weights of at most
0.06 and a unit-scaled input moves its gates by a few hundredths.
``"fan_in"`` rescales the same draws to U(±√(3 / input_dim)), variance
1 / input_dim (LeCun's rule). On the floor study's sources
(``leaderboards/v1/floor-study``, "input weights") it makes the GRUs fit their
training splits and lifts tri-info on nine of twelve (v1 Diffusion ManiSkill
0.520 → 0.689), but overfits the two Panda scripted-noisy sources (0.665 →
0.582, 0.570 → 0.474) and loses the mean fusion on the synthetic planted
failures of ``tests/test_tri_info.py`` (0.919 → 0.794), so it is not the
default for one signal's GRU. The joint GRU of the detection pipeline (one GRU
on every signal, :data:`~harness.detect.pipeline.JOINT`) always takes it: with
torch's input weights it fell below the floor on three of v1's four
learned-policy sources (``leaderboards/v1/floor-study``, "Late fusion against
joint fitting").

**Truncated backpropagation** (``truncation``, an option, off by default):
a batch is run in consecutive parts of ``truncation`` steps, the hidden state
carried from part to part with its gradient cut, and each part takes one
optimiser step. Training still takes the paper's number of steps (``epochs``
× batches of whole rollouts, :meth:`SignalGRU.updates_for`), so on rollouts
longer than ``truncation`` it makes fewer passes over the data, each step
costing a part instead of a whole rollout (at 400 steps and ``truncation=50``
an eighth of the arithmetic); rollouts no longer than ``truncation`` train
exactly as without it. It is off because it loses the signal on the
Meta-World ACT source: in-domain, split seed 0, test AUC 0.538 with
``truncation=50`` against 0.838 through whole rollouts (the summary floor:
0.702; ``leaderboards/v1/floor-study/truncation.md``), while on the 90-step
ManiSkill scripted source it gained (0.751 against 0.722 over two seeds).

Early stopping is an option
(``validation_fraction > 0``: a stratified validation split, ``patience``
epochs without improvement, the best epoch's weights kept). It is off by
default because the rule that ties training to data size here is measured:
on 75-rollout training sets (scripted-noisy PyBullet pick, 4 split seeds) a
20% split leaves ~15 validation rollouts, whose loss picks an epoch by noise
(best epochs 1–4 were common, i.e. a near-constant model) and costs a fifth of
the training data; test AUC 0.669 with early stopping, 0.718 without, against
the summary floor's 0.659. Turn it on from about a thousand training rollouts.

``min_updates`` (off by default) ties training to data size the other way: it
raises the epochs of a small training set until the optimiser takes at least
that many steps (the paper's 3,290 trajectories at 50 epochs took ~10,000; a
v1 protocol's ~180 at 50 epochs take ~600). Measured with
``benchmarks/suites/floor_study.py`` (v1 store, 3 split seeds): 2000 updates
gave test AUC 0.541 and 0.615 on act ManiSkill and PyBullet against 0.561 and
0.596 at the default, at 2.5x the fitting time, and barely lowered the
training loss (0.673 against 0.675). At the defaults every GRU ends near the
base-rate loss; what holds the fit back is the learning rate and
regularisation together with the signal, not the number of updates: an
unregularised GRU (hidden 32, rate 1e-2, no weight decay or dropout, 150
epochs; ``benchmarks/suites/gru_fit_check.py``) fits diffusion ManiSkill's
signals but not two of act ManiSkill's (see leaderboards/v1/floor-study).

Training runs in float32 through :func:`~harness.detect.gru_sequence.gru_sequence`
(torch's GRU equations with a hand-written backward pass; an epoch takes
1.4–1.7× less time than through ``nn.GRU``'s autograd at hidden 256 and 4×
less at hidden 32, ``benchmarks/test_detect_bench.py``; the AUCs quoted
above were measured with ``nn.GRU``), dropout drawing from the fit's own generator; the
module is an ordinary ``nn.GRU`` and head. :func:`fit_independent` fits
several signals' GRUs in parallel threads. Batch inference runs in float64
(a copy of the weights, through ``nn.GRU``); one step at a time
(:class:`StackedGRUStepper`, the online monitor's path) runs its matrix
products in float32, and agrees with the batch to about 1e-7.
"""

from __future__ import annotations

import contextvars
import math
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any, Self

import numba
import numpy as np

from harness import simd
from harness.detect.gru_sequence import Workspace, gru_sequence
from harness.errors import NotFittedError

_GLOBAL_SEED = threading.Lock()


def _module(input_dim: int, hidden_size: int, dropout: float) -> Any:
    import torch
    from torch import nn

    class GRUClassifier(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.gru = nn.GRU(input_dim, hidden_size, batch_first=True)
            self.head = nn.Sequential(nn.Linear(hidden_size, hidden_size // 2), nn.ReLU(), nn.Dropout(dropout),
                                      nn.Linear(hidden_size // 2, 1))

        def forward(self, inputs):
            """Logits at every step (inference: torch's GRU, any dtype, dropout as the mode says)."""
            return self.head(self.gru(inputs)[0]).squeeze(-1)

        def carry(self, inputs, state, generator, workspace=None):
            """Training: logits at every step of ``inputs`` from hidden ``state`` (B, H), and the hidden state
            after them, so that a sequence can run in consecutive parts. The GRU runs through
            :func:`~harness.detect.gru_sequence.gru_sequence` (float32, same equations as ``nn.GRU``) and
            dropout (in training mode) draws its mask from ``generator``, so that fits in several threads stay
            deterministic; ``workspace`` (a :class:`~harness.detect.gru_sequence.Workspace`) reuses its buffers
            from call to call."""
            hidden, last = gru_sequence(inputs, state, self.gru.weight_ih_l0, self.gru.weight_hh_l0,
                                        self.gru.bias_ih_l0, self.gru.bias_hh_l0, workspace)
            activations = torch.relu(self.head[0](hidden))
            if self.training and dropout > 0:
                keep = 1.0 - dropout
                activations = activations * torch.empty_like(activations).bernoulli_(keep, generator=generator) / keep
            return self.head[3](activations).squeeze(-1), last

    return GRUClassifier()


def _as_sequences(sequences: Sequence[np.ndarray]) -> list[np.ndarray]:
    out = []
    for index, sequence in enumerate(sequences):
        array = np.asarray(sequence, dtype=np.float64)
        array = array[:, None] if array.ndim == 1 else array
        if array.ndim != 2 or len(array) == 0:
            raise ValueError(f"sequence {index}: expected shape (T,) or (T, d) with T >= 1, got {array.shape}")
        if np.isinf(array).any():
            step = int(np.flatnonzero(np.isinf(array).any(1))[0])
            raise ValueError(f"sequence {index}: infinite value at step {step} (NaN marks an unscored step; "
                             "Inf is an error)")
        out.append(array)
    if len({s.shape[1] for s in out}) > 1:
        raise ValueError(f"sequences have different input dimensions {sorted({s.shape[1] for s in out})}")
    return out


def padded_batch(sequences: list[np.ndarray], dtype: Any) -> tuple[Any, Any]:
    """Sequences (T_i, d) zero-padded to a torch batch (B, T_max, d), and the (B, T_max) mask of scored steps.

    NaN (unscored) steps are fed as 0 and masked out, like padding.
    """
    import torch

    length = max(len(s) for s in sequences)
    batch = np.zeros((len(sequences), length, sequences[0].shape[1]))
    mask = np.zeros((len(sequences), length))
    for row, sequence in enumerate(sequences):
        scored = np.isfinite(sequence).all(axis=1)
        batch[row, :len(sequence)] = np.where(np.isfinite(sequence), sequence, 0.0)
        mask[row, :len(sequence)] = scored
    return torch.as_tensor(batch, dtype=dtype), torch.as_tensor(mask, dtype=dtype)


def stratified_split(labels: np.ndarray, fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(kept rows, held-out rows) of rollouts with trajectory ``labels``: ``fraction`` of each class held out
    (rounded), drawn with ``seed``; none held out when ``fraction <= 0``. Early stopping's validation split,
    and the held-out rollouts on which a detector chooses its fusion."""
    labels = np.asarray(labels, dtype=np.float64)
    rows = np.arange(len(labels))
    if fraction <= 0:
        return rows, rows[:0]
    rng = np.random.default_rng(seed)
    held = []
    for value in (0.0, 1.0):
        members = rng.permutation(rows[labels == value])
        held.extend(members[:int(round(fraction * len(members)))])
    held = np.sort(np.array(held, dtype=int))
    return np.setdiff1d(rows, held), held


def _per_step_loss(logits: Any, target: Any, mask: Any) -> Any:
    """The paper's loss on a batch: per-step BCE against each rollout's label, averaged over each rollout's scored
    (``mask``) steps, then over the rollouts that have any."""
    import torch

    per_step = torch.nn.functional.binary_cross_entropy_with_logits(
        logits, target[:, None].expand_as(logits), reduction="none")
    counts = mask.sum(dim=1)
    per_rollout = (per_step * mask).sum(dim=1) / counts.clamp(min=1.0)
    return per_rollout[counts > 0].mean()


#: ``SignalGRU(input_init=)``: torch's input weights, or weights scaled by the input's fan-in.
INPUT_INITS = ("torch", "fan_in")


def _fan_in_input_weights(gru: Any) -> None:
    """Input-to-gate weights scaled by the input's fan-in (LeCun's rule, variance 1 / input_dim): torch's
    draws U(±1/√hidden) rescaled to U(±√(3 / input_dim)), so no random number is drawn (the chrono draws stay
    the same) and the other weights are torch's; why, in the module docstring."""
    import torch

    with torch.no_grad():
        gru.weight_ih_l0.mul_(math.sqrt(3.0 / gru.input_size) * math.sqrt(gru.hidden_size))


def _chrono_update_gate(gru: Any, horizon: int) -> None:
    """Chrono initialisation (Tallec & Ollivier, 2018) of a one-layer GRU's update gate: bias log(u), u uniform
    on [1, horizon − 1] (drawn from torch's global generator), so that at a zero input each unit keeps its
    state with z = u / (1 + u), a memory of 1 + u steps, spread over 2 … ``horizon``, instead of torch's z ≈ ½
    (two steps) that a weak per-step signal must first learn to integrate away from."""
    import torch

    size = gru.hidden_size
    with torch.no_grad():
        gru.bias_ih_l0[size:2 * size] = torch.log(1.0 + torch.rand(size) * (horizon - 2))
        gru.bias_hh_l0[size:2 * size] = 0.0


class SignalGRU:
    """Sequence classifier with scikit-learn conventions: parameters in ``__init__``, learned attributes end in ``_``.

    Learned: ``model_`` (float32 torch module), ``input_dim_``, ``updates_``,
    ``passes_``, ``history_`` and ``best_epoch_`` (see :meth:`fit`).
    """

    def __init__(self, hidden_size: int = 256, epochs: int = 50, batch_size: int = 16, learning_rate: float = 1e-3,
                 weight_decay: float = 1e-4, dropout: float = 0.1, validation_fraction: float = 0.0,
                 patience: int = 10, min_updates: int = 0, truncation: int | None = None,
                 memory_horizon: int | None = None, input_init: str = "torch") -> None:
        self.hidden_size = hidden_size
        self.epochs = epochs
        self.batch_size = batch_size
        self.learning_rate = learning_rate
        self.weight_decay = weight_decay
        self.dropout = dropout
        self.validation_fraction = validation_fraction
        self.patience = patience
        self.min_updates = min_updates
        self.truncation = truncation
        self.memory_horizon = memory_horizon
        self.input_init = input_init
        if truncation is not None and truncation < 1:
            raise ValueError(f"truncation must be a number of steps >= 1 or None (whole sequences), got {truncation}")
        if memory_horizon is not None and memory_horizon < 2:
            raise ValueError(f"memory_horizon must be a number of steps >= 2 or None (torch's initialisation), "
                             f"got {memory_horizon}")
        if input_init not in INPUT_INITS:
            raise ValueError(f"input_init must be one of {INPUT_INITS}, got {input_init!r}")

    #: The hyperparameters, in ``__init__`` order.
    PARAMS = ("hidden_size", "epochs", "batch_size", "learning_rate", "weight_decay", "dropout",
              "validation_fraction", "patience", "min_updates", "truncation", "memory_horizon",
              "input_init")

    @classmethod
    def like(cls, owner: Any) -> SignalGRU:
        """An unfitted GRU with the hyperparameters a detector holds under the same names (:data:`PARAMS`)."""
        return cls(**{name: getattr(owner, name) for name in cls.PARAMS})

    def get_params(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in self.PARAMS}

    def fit(self, sequences: Sequence[np.ndarray], labels: Sequence[int], *, seed: int = 0) -> Self:
        """Train on per-step ``sequences`` with trajectory ``labels`` (1 = failure).

        Learned besides the model: ``updates_`` (optimiser steps taken), ``passes_`` (passes over the training
        rollouts, the last one possibly partial), ``history_`` (mean training loss per pass and, with
        validation, ``val_loss``) and ``best_epoch_`` (the pass whose weights are kept).
        """
        import torch

        sequences = _as_sequences(sequences)
        labels = np.asarray(labels, dtype=np.float64)
        if len(labels) != len(sequences) or len(sequences) == 0:
            raise ValueError(f"need one label per sequence: {len(sequences)} sequences, {len(labels)} labels")
        scored = [i for i, s in enumerate(sequences) if np.isfinite(s).all(axis=1).any()]
        if not scored:
            raise ValueError("no sequence has a scored (non-NaN) step; episodes may be shorter than the window")
        sequences, labels = [sequences[i] for i in scored], labels[scored]
        generator = torch.Generator().manual_seed(seed)
        train_rows, val_rows = stratified_split(labels, self.validation_fraction, seed)
        self.input_dim_ = sequences[0].shape[1]
        with _GLOBAL_SEED:  # torch initialises the weights from its global generator
            torch.manual_seed(seed)
            self.model_ = _module(self.input_dim_, self.hidden_size, self.dropout)
            if self.memory_horizon is not None:
                _chrono_update_gate(self.model_.gru, self.memory_horizon)
            if self.input_init == "fan_in":
                _fan_in_input_weights(self.model_.gru)
        optimizer = torch.optim.Adam(self.model_.parameters(), lr=self.learning_rate, weight_decay=self.weight_decay)
        target = torch.as_tensor(labels, dtype=torch.float32)
        self.history_: dict[str, list[float]] = {"loss": [], "val_loss": []}
        best = (np.inf, 0, None)
        budget = self.updates_for(len(train_rows))
        workspace = Workspace()
        self.updates_ = 0
        while self.updates_ < budget:
            self.model_.train()
            order = train_rows[torch.randperm(len(train_rows), generator=generator).numpy()]
            total, seen = 0.0, 0
            for start in range(0, len(order), self.batch_size):
                rows = order[start:start + self.batch_size]
                inputs, mask = padded_batch([sequences[i] for i in rows], torch.float32)
                total += self._train_batch(optimizer, inputs, mask, target[rows], budget, generator,
                                           workspace) * len(rows)
                seen += len(rows)
                if self.updates_ == budget:
                    break
            epoch = len(self.history_["loss"])
            self.history_["loss"].append(total / seen)
            if len(val_rows):
                self.model_.eval()
                with torch.no_grad():
                    inputs, mask = padded_batch([sequences[i] for i in val_rows], torch.float32)
                    val_loss = _per_step_loss(self.model_(inputs), target[val_rows], mask).item()
                self.history_["val_loss"].append(val_loss)
                if val_loss < best[0]:
                    best = (val_loss, epoch, {k: v.clone() for k, v in self.model_.state_dict().items()})
                elif epoch - best[1] >= self.patience:
                    break
        self.passes_ = len(self.history_["loss"])
        if best[2] is not None:
            self.model_.load_state_dict(best[2])
        self.best_epoch_ = best[1] if best[2] is not None else len(self.history_["loss"]) - 1
        self.model_.eval()
        self._inference = None
        return self

    def _train_batch(self, optimizer: Any, inputs: Any, mask: Any, target: Any, budget: int, generator: Any,
                     workspace: Workspace) -> float:
        """Optimiser steps on one batch, one per ``truncation`` steps of it (the hidden state carried from part
        to part, its gradient cut), until ``budget`` updates are taken; returns the batch's mean loss over the
        parts it trained on. A part with no scored step takes no update."""
        length = inputs.shape[1]
        part = length if self.truncation is None else self.truncation
        state, losses = inputs.new_zeros(inputs.shape[0], self.hidden_size), []
        for begin in range(0, length, part):
            window = slice(begin, begin + part)
            if not bool(mask[:, window].any()):
                continue
            logits, state = self.model_.carry(inputs[:, window], state, generator, workspace)
            loss = _per_step_loss(logits, target, mask[:, window])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            state = state.detach()
            losses.append(loss.item())
            self.updates_ += 1
            if self.updates_ == budget:
                break
        return float(np.mean(losses))

    def updates_for(self, n_train: int) -> int:
        """Optimiser steps of a fit on ``n_train`` training rollouts: those of ``epochs`` passes in batches of
        ``batch_size`` whole sequences (the paper's schedule), at least ``min_updates``.

        With ``truncation`` every ``truncation`` steps of a batch take one of these updates, so a fit on long
        rollouts takes the paper's number of optimiser steps in fewer passes over the data (each costs a
        fraction of a whole-sequence step); rollouts no longer than ``truncation`` train exactly as without it.
        """
        return max(self.epochs * math.ceil(n_train / self.batch_size), self.min_updates)

    def _inference_model(self) -> Any:
        import copy

        if not hasattr(self, "model_"):
            raise NotFittedError("SignalGRU is not fitted yet: call fit(sequences, labels) first")
        if getattr(self, "_inference", None) is None:
            self._inference = copy.deepcopy(self.model_).double().eval()
        return self._inference

    def predict_proba(self, sequences: Sequence[np.ndarray], batch_size: int = 256) -> list[np.ndarray]:
        """P(failure) at every step of each sequence (float64 inference), NaN at unscored (NaN) steps."""
        import torch

        model = self._inference_model()
        sequences = _as_sequences(sequences)
        out: list[np.ndarray] = []
        with torch.no_grad():
            for start in range(0, len(sequences), batch_size):
                chunk = sequences[start:start + batch_size]
                inputs, _ = padded_batch(chunk, torch.float64)
                probabilities = torch.sigmoid(model(inputs)).numpy()
                out.extend(np.where(np.isfinite(s).all(axis=1), probabilities[row, :len(s)], np.nan)
                           for row, s in enumerate(chunk))
        return out

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to rebuild the fitted model (see :meth:`from_state_dict`)."""
        if not hasattr(self, "model_"):
            raise NotFittedError("SignalGRU is not fitted yet")
        return {"params": self.get_params(), "input_dim": self.input_dim_, "weights": self.model_.state_dict(),
                "history": self.history_, "best_epoch": self.best_epoch_, "updates": self.updates_,
                "passes": self.passes_}

    @classmethod
    def from_state_dict(cls, state: dict[str, Any]) -> SignalGRU:
        gru = cls(**state["params"])
        gru.input_dim_ = state["input_dim"]
        gru.model_ = _module(gru.input_dim_, gru.hidden_size, gru.dropout)
        gru.model_.load_state_dict(state["weights"])
        gru.model_.eval()
        gru.history_ = state["history"]
        gru.best_epoch_ = state["best_epoch"]
        gru.updates_, gru.passes_ = state.get("updates"), state.get("passes")  # None: saved before they existed
        gru._inference = None
        return gru


_FIT_THREADS: contextvars.ContextVar[int | None] = contextvars.ContextVar("independent_fit_threads", default=None)


@contextmanager
def independent_fit_threads(threads: int) -> Iterator[None]:
    """Let :func:`fit_independent` use ``threads`` threads inside this block, whatever torch's own thread count:
    for a protocol cell, which runs torch on one thread (so that its other results do not depend on the
    machine) but may have more cores to itself. The models do not change."""
    if threads < 1:
        raise ValueError(f"threads must be at least 1, got {threads}")
    token = _FIT_THREADS.set(threads)
    try:
        yield
    finally:
        _FIT_THREADS.reset(token)


def fit_independent(grus: Sequence[SignalGRU], sequences: Sequence[Sequence[np.ndarray]], labels: Sequence[int],
                    seeds: Sequence[int]) -> list[SignalGRU]:
    """Fit unrelated GRUs (one per signal), ``grus[i]`` on ``sequences[i]`` with ``seeds[i]``, and return them.

    They run in as many threads as torch may use (``torch.get_num_threads()``, a direct fit has one per core)
    or as :func:`independent_fit_threads` allows, each fit single-threaded inside, so every model is the one
    a sequential fit gives, whatever the machine's core count. Torch's thread count is one while they run and
    restored after.
    """
    import torch

    workers = min(_FIT_THREADS.get() or torch.get_num_threads(), len(grus))
    jobs = list(zip(grus, sequences, seeds))
    if workers <= 1:
        return [gru.fit(inputs, labels, seed=seed) for gru, inputs, seed in jobs]
    from concurrent.futures import ThreadPoolExecutor

    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            return list(pool.map(lambda job: job[0].fit(job[1], labels, seed=job[2]), jobs))
    finally:
        torch.set_num_threads(previous)


class StackedGRUStepper:
    """Steps several fitted SignalGRUs (same hidden size) at once, carrying their hidden states.

    Each GRU reads some columns of one input vector: ``inputs[g]`` are GRU ``g``'s columns, in the order it
    was trained on (default: GRU ``g`` reads column ``g`` alone, one GRU per signal); a joint GRU reads
    several. A GRU is unscored (NaN) at a step where any of its columns is NaN.

    A compiled kernel follows torch's GRU equations (gates r, z, n in that
    order) in single precision: the weights are float32, which they are
    exactly (the models train in float32), and so are the two matrix-vector
    products of a step (hidden-to-gates and the head's first layer), which
    are nine tenths of its arithmetic and all of its memory traffic; the gate
    nonlinearities and the hidden state stay float64. The probabilities then
    agree with :meth:`SignalGRU.predict_proba` (float64) to about 1e-7
    (``tests/test_detect_components.py`` holds them to 1e-5), at a third of
    the float64 step's time: at hidden 256 a step reads 2.75 MB of weights,
    more than a core's L2 cache, so its speed is the L3 cache's bandwidth.
    """

    def __init__(self, grus: Sequence[SignalGRU], inputs: Sequence[Sequence[int]] | None = None) -> None:
        models = [gru._inference_model() for gru in grus]
        inputs = [(g,) for g in range(len(models))] if inputs is None else [tuple(c) for c in inputs]
        if len({m.gru.hidden_size for m in models}) != 1:
            raise ValueError("StackedGRUStepper needs GRUs of one hidden size")
        if len(inputs) != len(models) or any(m.gru.input_size != len(c) for m, c in zip(models, inputs)):
            raise ValueError(f"StackedGRUStepper: each GRU needs as many input columns as its input dimension "
                             f"({[m.gru.input_size for m in models]}), got {inputs}")

        def stacked(get, dtype=np.float64):
            return np.ascontiguousarray(np.stack([get(m).detach().double().numpy() for m in models]).astype(dtype))

        width = max(len(c) for c in inputs)
        self._hidden_size = models[0].gru.hidden_size
        self._columns = np.array([c + (-1,) * (width - len(c)) for c in inputs], dtype=np.int64)
        self._w_ih = np.zeros((len(models), width, 3 * self._hidden_size))  # column-major: one row per input
        for g, model in enumerate(models):
            self._w_ih[g, :len(inputs[g])] = model.gru.weight_ih_l0.detach().double().numpy().T
        self._b_ih = stacked(lambda m: m.gru.bias_ih_l0)
        self._w_hh = stacked(lambda m: m.gru.weight_hh_l0, np.float32)
        self._b_hh = stacked(lambda m: m.gru.bias_hh_l0)
        self._head_1 = stacked(lambda m: m.head[0].weight, np.float32)
        self._head_1_bias = stacked(lambda m: m.head[0].bias)
        self._head_2 = stacked(lambda m: m.head[3].weight[0])
        self._head_2_bias = stacked(lambda m: m.head[3].bias[0])
        self._gates = np.empty((len(models), 3 * self._hidden_size), dtype=np.float32)
        self._activations = np.empty((len(models), self._head_1.shape[1]), dtype=np.float32)
        self._scratch = np.empty(10 * self._hidden_size)
        self._width = int(self._columns.max()) + 1  # the input vector reaches at least this far
        self._step_inputs = np.empty(self._width)  # step_scaled's clipped inputs, not returned
        self._probabilities = np.empty(len(models))
        self.reset()

    def reset(self) -> None:
        self._hidden = np.zeros((len(self._w_ih), self._hidden_size))
        self._hidden_single = np.zeros((len(self._w_ih), self._hidden_size), dtype=np.float32)

    def step(self, x: np.ndarray | float) -> np.ndarray:
        """Advance every GRU by one step on the input vector ``x`` (each reads its columns); return each
        P(failure), NaN where one of its columns is NaN."""
        x = np.ascontiguousarray(np.reshape(x, -1), dtype=np.float64)
        self._check_width(len(x))
        out = np.empty(len(self._w_ih))
        _gru_step(x, *self._arrays(), out)
        return out

    def step_scaled(self, values: np.ndarray, center: np.ndarray, scale: np.ndarray, clip: float,
                    members: np.ndarray, scaled: np.ndarray) -> float:
        """One step from raw signal ``values`` in one compiled call, for an online monitor: write
        ``(values - center) / scale`` to ``scaled``, feed it clipped to ±``clip`` to the GRUs (``inf``: no
        clipping; NaN stays NaN), and return the mean P(failure) of the GRUs ``members``, summed in that
        order (NaN where one of them is unscored)."""
        if len(values) != len(self._step_inputs):
            self._check_width(len(values))
            self._step_inputs = np.empty(len(values))
        return _scaled_step(values, center, scale, clip, members, scaled, *self._arrays(), self._step_inputs,
                            self._probabilities)

    def _check_width(self, width: int) -> None:
        if width < self._width:
            raise ValueError(f"the GRUs read input columns up to {self._width - 1}; got {width} inputs")

    def _arrays(self) -> tuple[np.ndarray, ...]:
        return (self._columns, self._w_ih, self._b_ih, self._w_hh, self._b_hh, self._head_1, self._head_1_bias,
                self._head_2, self._head_2_bias, self._hidden, self._hidden_single, self._gates, self._activations,
                self._scratch)


@numba.njit(nogil=True, cache=True, error_model="numpy")
def _scaled_step(values: np.ndarray, center: np.ndarray, scale: np.ndarray, clip: float, members: np.ndarray,
                 scaled: np.ndarray, columns: np.ndarray, w_ih: np.ndarray, b_ih: np.ndarray, w_hh: np.ndarray,
                 b_hh: np.ndarray, head_1: np.ndarray, head_1_bias: np.ndarray, head_2: np.ndarray,
                 head_2_bias: np.ndarray, hidden: np.ndarray, hidden_single: np.ndarray, gates: np.ndarray,
                 activations: np.ndarray, scratch: np.ndarray, bounded: np.ndarray,
                 probabilities: np.ndarray) -> float:
    """:meth:`StackedGRUStepper.step_scaled`: the scaling of :class:`~harness.info.MetricScaler` (the same
    float64 operations), :func:`_gru_step`, and the mean of the fused probabilities."""
    for q in range(values.shape[0]):
        scaled[q] = (values[q] - center[q]) / scale[q]
        bounded[q] = -clip if scaled[q] < -clip else (clip if scaled[q] > clip else scaled[q])
    _gru_step(bounded, columns, w_ih, b_ih, w_hh, b_hh, head_1, head_1_bias, head_2, head_2_bias, hidden,
              hidden_single, gates, activations, scratch, probabilities)
    total = 0.0
    for member in members:
        total += probabilities[member]
    return total / members.shape[0]


@numba.njit(nogil=True, cache=True, error_model="numpy")
def _gru_step(x: np.ndarray, columns: np.ndarray, w_ih: np.ndarray, b_ih: np.ndarray, w_hh: np.ndarray,
              b_hh: np.ndarray, head_1: np.ndarray, head_1_bias: np.ndarray, head_2: np.ndarray,
              head_2_bias: np.ndarray, hidden: np.ndarray, hidden_single: np.ndarray, gates: np.ndarray,
              activations: np.ndarray, scratch: np.ndarray, out: np.ndarray) -> None:
    """One step of every GRU and its head; GRU ``g`` reads ``x[columns[g]]`` (``-1`` pads the list). A NaN
    column is fed as 0, as :func:`padded_batch` does, and makes the GRU's step unscored (NaN).

    ``scratch`` holds 10 × hidden float64 values: the inputs' drive of the three gates, the gates'
    pre-activations, their values and :mod:`harness.simd`'s work space, kept apart so that every elementwise
    loop vectorises.
    """
    signals, size = hidden.shape
    drive = scratch[:3 * size]
    pre = scratch[3 * size:5 * size]
    rz = scratch[5 * size:7 * size]
    work = scratch[7 * size:9 * size]
    new = scratch[9 * size:10 * size]
    for g in range(signals):
        unscored = False
        for i in range(3 * size):
            drive[i] = b_ih[g, i]
        for j in range(columns.shape[1]):
            column = columns[g, j]
            if column < 0:
                break
            if math.isnan(x[column]):
                unscored = True
                continue
            value = x[column]
            for i in range(3 * size):
                drive[i] += w_ih[g, j, i] * value
        simd.matvec(w_hh[g], hidden_single[g], gates[g])
        for i in range(2 * size):
            pre[i] = drive[i] + (gates[g, i] + b_hh[g, i])
        simd.sigmoid(pre, rz, work)
        for i in range(size):
            pre[i] = drive[2 * size + i] + rz[i] * (gates[g, 2 * size + i] + b_hh[g, 2 * size + i])
        simd.tanh(pre[:size], new, work[:size])
        for i in range(size):
            hidden[g, i] = new[i] + rz[size + i] * (hidden[g, i] - new[i])
            hidden_single[g, i] = hidden[g, i]
        simd.matvec(head_1[g], hidden_single[g], activations[g])
        logit = head_2_bias[g]
        for row in range(head_1.shape[1]):
            activation = activations[g, row] + head_1_bias[g, row]
            if activation > 0.0:
                logit += head_2[g, row] * activation
        out[g] = math.nan if unscored else 1.0 / (1.0 + math.exp(-logit))
