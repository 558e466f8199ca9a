"""A GRU layer over whole sequences for training, with a hand-written backward pass.

torch's CPU GRU runs its backward pass through autograd's graph of a dozen
small operations per time step; at the SignalGRU's batch of 16 rollouts and
hidden 256 that costs about 690 µs a step (forward and backward), of which
the two matrix products that must run step by step (hidden-to-gates forward,
gate gradients to the previous hidden state backward) are about 200 µs.
:func:`gru_sequence` keeps those two products per step (torch's ``addmm``),
fuses each step's elementwise gate arithmetic into one compiled call, and
takes the weight gradients after the time loop as single large matrix
products over all steps (``dW_hh = Σ_t dgates_tᵀ h_{t-1}``), which run near
the core's peak.

The equations are torch's (``torch.nn.GRU``, gates r, z, n in that order)::

    r = σ(W_ir x + b_ir + W_hr h + b_hr)
    z = σ(W_iz x + b_iz + W_hz h + b_hz)
    n = tanh(W_in x + b_in + r ⊙ (W_hn h + b_hn))
    h' = (1 − z) ⊙ n + z ⊙ h

so a module's ``nn.GRU`` parameters plug in unchanged and the trained module
runs anywhere ``nn.GRU`` does. It works in float32 (training) and float64
(``tests/test_gru_sequence.py`` checks its gradients against finite
differences and against ``nn.GRU``'s autograd). The gate nonlinearities are
evaluated in float64 (:mod:`harness.simd`) and rounded to the working type.
"""

from __future__ import annotations

import functools
from typing import Any

import numba
import numpy as np

from harness import simd


class Workspace:
    """Buffers that a training loop's :func:`gru_sequence` calls reuse from batch to batch.

    A forward and backward pass over 16 rollouts of 400 steps at hidden 256 needs about 60 MB of buffers;
    allocated afresh each batch, their first writes cost one page fault per 4 KB (about a sixth of the
    batch's time). Reused, they cost nothing after the first batch. The buffers belong to the latest call:
    its outputs are views of them, valid until the next call with the same workspace, and a backward pass
    after a later call raises instead of reading overwritten values.
    """

    def __init__(self) -> None:
        self._buffers: dict[str, Any] = {}
        self.calls = 0

    def take(self, name: str, shape: tuple[int, ...], like: Any) -> Any:
        """A buffer of ``shape`` with ``like``'s dtype, reusing the last one of that name when it is large enough."""
        size = int(np.prod(shape))
        buffer = self._buffers.get(name)
        if buffer is None or buffer.numel() < size or buffer.dtype != like.dtype:
            buffer = self._buffers[name] = like.new_empty(size)
        return buffer[:size].view(shape)


def gru_sequence(inputs: Any, state: Any, weight_ih: Any, weight_hh: Any, bias_ih: Any, bias_hh: Any,
                 workspace: Workspace | None = None) -> tuple[Any, Any]:
    """Run a one-layer GRU over ``inputs`` (B, T, d) from hidden ``state`` (B, H), in float32.

    Returns the hidden states at every step (B, T, H) and the last one (B, H); both are differentiable with
    respect to the weights, biases, inputs and ``state``. With a ``workspace`` the buffers are reused across
    calls (see :class:`Workspace`: the outputs then hold until the next call with it).
    """
    tensors = (inputs, state, weight_ih, weight_hh, bias_ih, bias_hh)
    if any(t.dtype != tensors[0].dtype for t in tensors) or tensors[0].dtype.itemsize != 4:
        raise TypeError(f"gru_sequence runs in float32; got {[str(t.dtype) for t in tensors]}")
    return _function().apply(*tensors, workspace or Workspace())


@functools.cache
def _function() -> Any:
    """The autograd Function, built on first use so that importing this module does not import torch."""
    import torch

    class GRUSequence(torch.autograd.Function):
        @staticmethod
        def forward(ctx, inputs, state, weight_ih, weight_hh, bias_ih, bias_hh, workspace):  # type: ignore[override]
            batch, steps, features = inputs.shape
            size = weight_hh.shape[1]
            workspace.calls += 1
            ctx.workspace, ctx.call = workspace, workspace.calls
            input_gates = workspace.take("input_gates", (steps, batch, 3 * size), inputs)
            torch.addmm(bias_ih, inputs.transpose(0, 1).reshape(steps * batch, features), weight_ih.t(),
                        out=input_gates.view(steps * batch, 3 * size))
            hidden = workspace.take("hidden", (steps + 1, batch, size), inputs)
            hidden[0] = state
            gates = workspace.take("gates", (steps, batch, 3 * size), inputs)
            hidden_n = workspace.take("hidden_n", (steps, batch, size), inputs)
            hidden_gates = inputs.new_empty(batch, 3 * size)
            weight_hh_t = weight_hh.detach().t().contiguous()
            arrays = [t.numpy() for t in (input_gates, hidden, gates, hidden_n, hidden_gates)]
            input_np, hidden_np, gates_np, hidden_n_np, hidden_gates_np = arrays
            scratch = np.empty(4 * size, dtype=np.float32)
            for t in range(steps):
                torch.addmm(bias_hh, hidden[t], weight_hh_t, out=hidden_gates)
                _cell_forward(input_np[t], hidden_gates_np, hidden_np[t], gates_np[t], hidden_n_np[t],
                              hidden_np[t + 1], scratch)
            ctx.save_for_backward(inputs, weight_ih, weight_hh)
            ctx.buffers = (hidden, gates, hidden_n)
            return hidden[1:].transpose(0, 1), hidden[steps].clone()

        @staticmethod
        def backward(ctx, grad_outputs, grad_last):  # type: ignore[override]
            if ctx.workspace.calls != ctx.call:
                raise RuntimeError("gru_sequence: its workspace was used by a later call before this backward "
                                   "pass; give each pending backward pass its own Workspace")
            inputs, weight_ih, weight_hh = ctx.saved_tensors
            hidden, gates, hidden_n = ctx.buffers
            steps, batch, size = hidden_n.shape
            step_inputs = inputs.transpose(0, 1).contiguous()
            carried = grad_last.contiguous().clone()
            upstream = ctx.workspace.take("upstream", (steps, batch, size), hidden)
            upstream.copy_(grad_outputs.transpose(0, 1))
            hidden_gate_grads = ctx.workspace.take("hidden_gate_grads", (steps, batch, 3 * size), hidden)
            grad_weight_ih_t = weight_ih.new_zeros(weight_ih.shape[::-1])
            grad_bias_ih = hidden.new_zeros(3 * size)
            grad_bias_hh = hidden.new_zeros(3 * size)
            grad_inputs = torch.empty_like(step_inputs) if ctx.needs_input_grad[0] else step_inputs.new_empty(0, 0, 0)
            direct = hidden.new_empty(batch, size)
            weight_hh = weight_hh.detach()
            arrays = [t.numpy() for t in (upstream, carried, hidden, gates, hidden_n, hidden_gate_grads, step_inputs,
                                          weight_ih.detach().t().contiguous(), grad_weight_ih_t, grad_bias_ih,
                                          grad_bias_hh, grad_inputs, direct, hidden.new_empty(3 * size))]
            for t in range(steps - 1, -1, -1):
                _cell_backward(t, *arrays)
                torch.addmm(direct, hidden_gate_grads[t], weight_hh, out=carried)
            grad_weight_hh = (hidden_gate_grads.view(steps * batch, 3 * size).t()
                              @ hidden[:-1].reshape(steps * batch, size))
            return (grad_inputs.transpose(0, 1) if ctx.needs_input_grad[0] else None, carried,
                    grad_weight_ih_t.t(), grad_weight_hh, grad_bias_ih, grad_bias_hh, None)

    return GRUSequence


@numba.njit(nogil=True, cache=True, error_model="numpy")
def _cell_forward(input_gates: np.ndarray, hidden_gates: np.ndarray, hidden: np.ndarray, gates: np.ndarray,
                  hidden_n: np.ndarray, new_hidden: np.ndarray, scratch: np.ndarray) -> None:
    """One step for a batch (float32): from the input and hidden contributions (B, 3H) and h (B, H), write the
    gates r, z, n (B, 3H), W_hn h + b_hn (B, H) and h' (B, H). ``scratch`` holds 4·H float32 values."""
    size = hidden.shape[1]
    pre = scratch[:2 * size]
    work = scratch[2 * size:]
    for b in range(hidden.shape[0]):
        for i in range(2 * size):
            pre[i] = input_gates[b, i] + hidden_gates[b, i]
        simd.sigmoid_single(pre, gates[b, :2 * size], work)
        for i in range(size):
            hidden_n[b, i] = hidden_gates[b, 2 * size + i]
            pre[i] = input_gates[b, 2 * size + i] + gates[b, i] * hidden_n[b, i]
        simd.tanh_single(pre[:size], gates[b, 2 * size:], work[:size])
        for i in range(size):
            n = gates[b, 2 * size + i]
            new_hidden[b, i] = n + gates[b, size + i] * (hidden[b, i] - n)


@numba.njit(nogil=True, cache=True, error_model="numpy")
def _cell_backward(t: int, upstream: np.ndarray, carried: np.ndarray, hidden: np.ndarray, gates: np.ndarray,
                   hidden_n: np.ndarray, hidden_gate_grads: np.ndarray, inputs: np.ndarray, weight_ih_t: np.ndarray,
                   grad_weight_ih_t: np.ndarray, grad_bias_ih: np.ndarray, grad_bias_hh: np.ndarray,
                   grad_inputs: np.ndarray, direct: np.ndarray, input_side: np.ndarray) -> None:
    """The gradients of step ``t`` for a batch (arrays indexed by step first, as the forward pass saved them).

    From dL/dh' (``upstream[t]`` from this step's output plus ``carried`` from the later steps), write the
    gradients of the hidden-side gate pre-activations W_hh h + b_hh (``hidden_gate_grads[t]``), add this
    step's terms to the input-side weight gradient (transposed, (d, 3H)) and both bias gradients, write
    dL/dx_t to ``grad_inputs[t]`` when ``grad_inputs`` has rows (it is empty when the inputs need no
    gradient), and write the part of dL/dh that bypasses the gates, z ⊙ dL/dh' (``direct``). The caller adds
    ``hidden_gate_grads[t] @ W_hh`` to ``direct`` to get dL/dh for the step before. ``input_side`` is scratch
    for one row of the input-side gate gradients, which differ from the hidden side's in the n gate (r scales
    it on the hidden side only).
    """
    batch, size = carried.shape
    grads = hidden_gate_grads[t]
    for b in range(batch):
        for i in range(size):
            grad = upstream[t, b, i] + carried[b, i]
            r = gates[t, b, i]
            z = gates[t, b, size + i]
            n = gates[t, b, 2 * size + i]
            grad_n = grad * (1 - z) * (1 - n * n)
            grad_r = grad_n * hidden_n[t, b, i] * r * (1 - r)
            grad_z = grad * (hidden[t, b, i] - n) * z * (1 - z)
            grads[b, i] = input_side[i] = grad_r
            grads[b, size + i] = input_side[size + i] = grad_z
            grads[b, 2 * size + i] = grad_n * r
            input_side[2 * size + i] = grad_n
            direct[b, i] = grad * z
        for j in range(3 * size):
            grad_bias_hh[j] += grads[b, j]
            grad_bias_ih[j] += input_side[j]
        for f in range(weight_ih_t.shape[0]):
            value = inputs[t, b, f]
            for j in range(3 * size):
                grad_weight_ih_t[f, j] += input_side[j] * value
            if grad_inputs.shape[0]:
                total = 0.0
                for j in range(3 * size):
                    total += input_side[j] * weight_ih_t[f, j]
                grad_inputs[t, b, f] = total
