"""MLPs shared by the algorithms: a plain MLP, an ensemble evaluated as one batched network, HIQL's goal_rep."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch as th
from torch import nn
from torch.nn import functional as F


def reference_bound(fan_in: int, fan_out: int, scale: float = 1.0) -> float:
    """``b = sqrt(3 scale / fan_avg)`` of OGBench's (flax's) variance-scaling uniform initialisation."""
    return math.sqrt(6.0 * scale / (fan_in + fan_out))


def reference_init_(linear: nn.Linear, scale: float = 1.0) -> nn.Linear:
    """OGBench's initialisation: weights ``U(-b, b)`` with :func:`reference_bound`; zero bias."""
    fan_out, fan_in = linear.weight.shape
    bound = reference_bound(fan_in, fan_out, scale)
    with th.no_grad():
        linear.weight.uniform_(-bound, bound)
        linear.bias.zero_()
    return linear


def mlp(
    in_dim: int,
    hidden: Sequence[int],
    out_dim: int | None,
    activation: type[nn.Module] = nn.GELU,
    layer_norm: bool = False,
    zero_last: bool = False,
    reference_init: bool = True,
) -> nn.Sequential:
    """Plain MLP: ``[Linear -> activation -> (LayerNorm)] * len(hidden) -> Linear``, OGBench's order (the
    LayerNorm follows the activation) and, by default, its initialisation.

    :param in_dim: input features
    :param hidden: hidden layer widths
    :param out_dim: output features; ``None`` ends on the last (activated) hidden layer
    :param activation: activation class, instantiated once per layer
    :param layer_norm: LayerNorm after each hidden activation
    :param zero_last: zero the weights and bias of the output layer (a flow block then starts as the identity)
    :param reference_init: :func:`reference_init_` (OGBench) rather than torch's default (``U(+-1/sqrt(fan_in))``
        weights and biases); flows keep torch's, whose random biases fit small couplings faster (tests/test_flows.py)
    """
    init = reference_init_ if reference_init else (lambda linear: linear)
    layers: list[nn.Module] = []
    width = in_dim
    for h in hidden:
        layers.append(init(nn.Linear(width, h)))
        layers.append(activation())
        if layer_norm:
            layers.append(nn.LayerNorm(h))
        width = h
    if out_dim is not None:
        last = init(nn.Linear(width, out_dim))
        if zero_last:
            nn.init.zeros_(last.weight)
            nn.init.zeros_(last.bias)
        layers.append(last)
    return nn.Sequential(*layers)


class EnsembleMLP(nn.Module):
    """``n`` independent MLPs with stacked weights (one parameter per layer, ``[n, fan_in, fan_out]``).

    The members of IVL's two value heads see the same input, so their first layer is one matmul of the shared
    input against the members' weights side by side. After it, each member runs its own ``addmm`` and affine
    ``layer_norm`` on its slice of the stack. This is torch's fastest path for every op, 9-17% faster on the CPU
    than one ``baddbmm`` per layer, which needed a LayerNorm without affine and a broadcast ``addcmul`` after it
    (benchmarks/RESULTS.md).

    :param n: ensemble members
    :param in_dim: input features
    :param hidden: hidden widths
    :param out_dim: outputs per member
    :param layer_norm: per-member LayerNorm after each hidden activation
    """

    def __init__(self, n: int, in_dim: int, hidden: Sequence[int], out_dim: int = 1, layer_norm: bool = True) -> None:
        super().__init__()
        self.n, self.layer_norm = n, layer_norm
        dims = [in_dim, *hidden, out_dim]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        self.ln_weights = nn.ParameterList()
        self.ln_biases = nn.ParameterList()
        for i, (fan_in, fan_out) in enumerate(zip(dims[:-1], dims[1:])):
            # reference_init_, member by member.
            bound = reference_bound(fan_in, fan_out)
            self.weights.append(nn.Parameter(th.empty(n, fan_in, fan_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(th.zeros(n, 1, fan_out)))
            if layer_norm and i < len(hidden):
                self.ln_weights.append(nn.Parameter(th.ones(n, 1, fan_out)))
                self.ln_biases.append(nn.Parameter(th.zeros(n, 1, fan_out)))

    def forward(self, x: th.Tensor) -> th.Tensor:
        """:param x: ``[B, in_dim]`` (shared by all members) or ``[n, B, in_dim]``
        :return: ``[n, B, out_dim]``"""
        last = len(self.weights) - 1
        if x.dim() == 2:
            # A shared input meets all members in one wider matmul: [B, in] @ [in, n * out].
            w, b = self.weights[0], self.biases[0]
            fan_in, fan_out = w.shape[1], w.shape[2]
            wide = th.addmm(b.view(1, -1), x, w.permute(1, 0, 2).reshape(fan_in, self.n * fan_out))
            hs = list(wide.split(fan_out, dim=1))
        else:
            hs = [th.addmm(self.biases[0][m], x[m], self.weights[0][m]) for m in range(self.n)]
        for i in range(len(self.weights)):
            if i > 0:
                hs = [th.addmm(self.biases[i][m], h, self.weights[i][m]) for m, h in enumerate(hs)]
            if i < last:
                hs = [F.gelu(h) for h in hs]
                if self.layer_norm:
                    hs = [
                        F.layer_norm(h, h.shape[-1:], self.ln_weights[i][m, 0], self.ln_biases[i][m, 0])
                        for m, h in enumerate(hs)
                    ]
        return th.stack(hs)


class GoalRep(nn.Module):
    """HIQL's goal representation ``phi(s, g) = sqrt(d) * h / ||h||``, ``h = MLP([s; g])``.

    :param obs_dim: state features
    :param goal_dim: goal features
    :param hidden: hidden widths
    :param rep_dim: ``d``, the representation size
    :param layer_norm: LayerNorm in the MLP
    """

    def __init__(self, obs_dim: int, goal_dim: int, hidden: Sequence[int], rep_dim: int, layer_norm: bool = True) -> None:
        super().__init__()
        self.rep_dim = rep_dim
        self.net = mlp(obs_dim + goal_dim, hidden, rep_dim, layer_norm=layer_norm)

    def forward(self, obs: th.Tensor, goal: th.Tensor) -> th.Tensor:
        return length_normalize(self.net(th.cat([obs, goal], dim=-1)))


def length_normalize(h: th.Tensor, eps: float = 1e-6) -> th.Tensor:
    """Project onto the sphere of radius ``sqrt(d)``, where HIQL's subgoal representations live."""
    return h * (math.sqrt(h.shape[-1]) / (h.norm(dim=-1, keepdim=True) + eps))


@th.no_grad()
def polyak_update(params: Sequence[th.Tensor], target_params: Sequence[th.Tensor], tau: float) -> None:
    """``target <- (1 - tau) * target + tau * online``, fused over all tensors."""
    th._foreach_lerp_(list(target_params), list(params), tau)
