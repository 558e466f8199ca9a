"""harness.detect.gru_sequence: the training GRU's hand-written backward pass against torch's own GRU."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from harness.detect.gru_sequence import Workspace, gru_sequence


def _case(features: int, seed: int = 0) -> tuple[torch.nn.GRU, torch.Tensor, torch.Tensor]:
    torch.manual_seed(seed)
    reference = torch.nn.GRU(features, 8, batch_first=True)
    inputs = torch.randn(3, 11, features, requires_grad=True)
    state = torch.randn(3, 8, requires_grad=True)
    return reference, inputs, state


def _parameters(gru: torch.nn.GRU) -> list[torch.Tensor]:
    return [gru.weight_ih_l0, gru.weight_hh_l0, gru.bias_ih_l0, gru.bias_hh_l0]


@pytest.mark.parametrize("features", [1, 3])
def test_outputs_and_every_gradient_equal_torch_gru_autograd(features):
    reference, inputs, state = _case(features)
    expected, expected_last = reference(inputs, state[None])
    weights = torch.randn_like(expected), torch.randn(3, 8)
    wanted = [inputs, state, *_parameters(reference)]
    expected_grads = torch.autograd.grad((expected * weights[0]).sum() + (expected_last[0] * weights[1]).sum(),
                                         wanted)
    outputs, last = gru_sequence(inputs, state, *_parameters(reference))
    np.testing.assert_allclose(outputs.detach(), expected.detach(), atol=1e-6)
    np.testing.assert_allclose(last.detach(), expected_last[0].detach(), atol=1e-6)
    grads = torch.autograd.grad((outputs * weights[0]).sum() + (last * weights[1]).sum(), wanted)
    for name, grad, expected_grad in zip(["inputs", "state", "w_ih", "w_hh", "b_ih", "b_hh"], grads, expected_grads):
        scale = float(expected_grad.abs().max())
        assert float((grad - expected_grad).abs().max()) <= 1e-5 * scale, name


def test_a_workspace_reused_before_the_backward_pass_raises_instead_of_reading_overwritten_buffers():
    reference, inputs, state = _case(1)
    workspace = Workspace()
    outputs, last = gru_sequence(inputs, state, *_parameters(reference), workspace=workspace)
    gru_sequence(inputs, state, *_parameters(reference), workspace=workspace)
    with pytest.raises(RuntimeError, match="used by a later call"):
        last.sum().backward(retain_graph=True)
    with pytest.raises(RuntimeError):  # the outputs are views of the rewritten buffer: torch's own check
        outputs.sum().backward()


def test_a_reused_workspace_gives_the_same_gradients_as_fresh_buffers():
    reference, inputs, state = _case(1)
    workspace = Workspace()
    grads = []
    for shared in (None, workspace, workspace):
        outputs, _ = gru_sequence(inputs, state, *_parameters(reference), workspace=shared)
        grads.append(torch.autograd.grad(outputs.square().sum(), _parameters(reference)))
    for fresh, reused in zip(grads[0], grads[2]):
        assert torch.equal(fresh, reused)


def test_only_float32_runs():
    reference, inputs, state = _case(1)
    with pytest.raises(TypeError, match="float32"):
        gru_sequence(inputs.double(), state.double(), *[p.double() for p in _parameters(reference)])
