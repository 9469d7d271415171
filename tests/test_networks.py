"""The shared networks: OGBench's layer order and initialisation, the stacked ensemble, goal_rep, Polyak."""

from __future__ import annotations

import math

import pytest
import torch as th
from torch import nn

from sb3_nfhiql.common.nn.heads import DiagGaussianHead
from sb3_nfhiql.common.nn.networks import EnsembleMLP, GoalRep, OutputLinear, mlp, polyak_update, reference_init_


def test_mlp_puts_layer_norm_after_the_activation() -> None:
    net = mlp(3, (8, 8), 2, layer_norm=True)
    kinds = [type(m) for m in net]
    # the output layer computes in float32 under bfloat16 autocast (tests/test_precision.py)
    assert kinds == [nn.Linear, nn.GELU, nn.LayerNorm, nn.Linear, nn.GELU, nn.LayerNorm, OutputLinear]
    assert [type(m) for m in mlp(3, (8,), None)] == [nn.Linear, nn.GELU]


def test_reference_init_matches_the_variance_scaling_law() -> None:
    th.manual_seed(0)
    fan_in, fan_out = 512, 256
    layer = reference_init_(nn.Linear(fan_in, fan_out))
    bound = math.sqrt(6.0 / (fan_in + fan_out))
    assert layer.weight.abs().max() <= bound
    # U(-b, b) has variance b^2 / 3 = 2 / (fan_in + fan_out); 131k draws pin it to within 1%.
    assert layer.weight.var().item() == pytest.approx(2.0 / (fan_in + fan_out), rel=0.01)
    assert th.count_nonzero(layer.bias) == 0
    small = reference_init_(nn.Linear(fan_in, fan_out), scale=1e-2)
    assert small.weight.var().item() == pytest.approx(2e-2 / (fan_in + fan_out), rel=0.01)


def test_gaussian_head_starts_near_zero_actions() -> None:
    th.manual_seed(0)
    head = DiagGaussianHead(4, 6, hidden=(64, 64))
    mean = head.deterministic(th.randn(256, 6))
    assert mean.abs().max() < 0.1, "OGBench's actor output layer is initialised at scale 1e-2"


@pytest.mark.parametrize("layer_norm", [True, False])
def test_ensemble_members_are_independent_mlps(layer_norm: bool) -> None:
    th.manual_seed(0)
    ens = EnsembleMLP(3, 5, (16, 16), out_dim=2, layer_norm=layer_norm)
    with th.no_grad():  # non-trivial biases and LayerNorm affines, different per member
        for p in [*ens.biases, *ens.ln_weights, *ens.ln_biases]:
            p.normal_()
    x = th.randn(7, 5)
    shared, stacked = ens(x), ens(x.expand(3, 7, 5).contiguous())
    assert shared.shape == (3, 7, 2)
    th.testing.assert_close(shared, stacked)
    for i in range(3):
        ref = mlp(5, (16, 16), 2, layer_norm=layer_norm)
        linears = [m for m in ref if isinstance(m, nn.Linear)]
        norms = [m for m in ref if isinstance(m, nn.LayerNorm)]
        with th.no_grad():
            for k, lin in enumerate(linears):
                lin.weight.copy_(ens.weights[k][i].T)
                lin.bias.copy_(ens.biases[k][i, 0])
            for k, ln in enumerate(norms):
                ln.weight.copy_(ens.ln_weights[k][i, 0])
                ln.bias.copy_(ens.ln_biases[k][i, 0])
        th.testing.assert_close(shared[i], ref(x))


def test_ensemble_gradients_reach_each_member_alone() -> None:
    th.manual_seed(0)
    ens = EnsembleMLP(2, 4, (8, 8), out_dim=1)
    ens(th.randn(5, 4))[1].sum().backward()  # member 1 only
    for group in (ens.weights, ens.biases, ens.ln_weights, ens.ln_biases):
        for p in group:
            assert p.grad is not None and th.count_nonzero(p.grad[0]) == 0 and th.count_nonzero(p.grad[1]) > 0


def test_ensemble_init_matches_reference_init() -> None:
    th.manual_seed(0)
    ens = EnsembleMLP(2, 512, (256,), out_dim=1)
    assert ens.weights[0].var().item() == pytest.approx(2.0 / (512 + 256), rel=0.02)
    assert all(th.count_nonzero(b) == 0 for b in ens.biases)


def test_goal_rep_lies_on_the_sphere_of_radius_sqrt_d() -> None:
    th.manual_seed(0)
    rep = GoalRep(3, 2, (16,), rep_dim=10)
    z = rep(th.randn(32, 3), th.randn(32, 2))
    th.testing.assert_close(z.norm(dim=-1), th.full((32,), math.sqrt(10)), rtol=1e-5, atol=1e-5)


def test_polyak_update_moves_targets_by_tau() -> None:
    online, target = [th.ones(3), th.full((2, 2), 2.0)], [th.zeros(3), th.zeros(2, 2)]
    polyak_update(online, target, tau=0.25)
    th.testing.assert_close(target[0], th.full((3,), 0.25))
    th.testing.assert_close(target[1], th.full((2, 2), 0.5))


def test_flow_nets_keep_torch_default_init() -> None:
    th.manual_seed(0)
    net = mlp(4, (32,), 6, reference_init=False, zero_last=True)
    assert th.count_nonzero(net[0].bias) > 0, "torch's default draws the biases"
    assert th.count_nonzero(net[-1].weight) == 0 and th.count_nonzero(net[-1].bias) == 0
