"""MLPs shared by the algorithms: a plain MLP, an ensemble evaluated as one batched network, HIQL's goal_rep.

Each network also exports itself for the NumPy runtime (:mod:`sb3_nfhiql.common.export.runtime`): :func:`export_mlp`
beside :func:`mlp`, :meth:`EnsembleMLP.export` beside its ``forward``. An export writes the layer's arrays into a
dict under names built from ``prefix`` and returns its JSON-able spec, or None where the runtime has no such
layer (the caller then stays with PyTorch).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th
from torch import nn
from torch.nn import functional as F

from sb3_nfhiql.common.nn.precision import float32_region, upcast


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


class OutputLinear(nn.Linear):
    """A network's last layer, computed in float32 also under bfloat16 autocast (``precision="bf16"``).

    A bfloat16 result keeps 8 significant bits: a value of -50 moves in steps of 0.25, coarser than the advantages
    (differences of two values, about 1) that weight both actors, and a flow's log-scales and shifts would be
    rounded the same way. The output layers are a sliver of a step's FLOPs. Same parameters and state-dict keys as
    ``nn.Linear``; in float32 it computes exactly what ``nn.Linear`` does.
    """

    def forward(self, x: th.Tensor) -> th.Tensor:
        with float32_region(x):
            return F.linear(upcast(x), self.weight, self.bias)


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
        last = init(OutputLinear(width, out_dim))
        if zero_last:
            nn.init.zeros_(last.weight)
            nn.init.zeros_(last.bias)
        layers.append(last)
    return nn.Sequential(*layers)


def as_array(t: th.Tensor, copy: bool) -> np.ndarray:
    """A NumPy copy of a tensor, or (``copy=False``, CPU tensors) a view that sees its in-place updates.

    :param t: the tensor
    :param copy: copy it (an export), or view it
    """
    a = t.detach().cpu().numpy()
    return a.copy() if copy else a


def describes(obj: Any, cls: type, *names: str) -> bool:
    """Whether ``type(obj)`` still runs ``cls``'s own methods ``names``: an export written for ``cls`` describes
    those methods, and would be stale for a subclass that overrides one of them.

    :param obj: the module or policy being exported
    :param cls: the class whose methods the export was written for
    :param names: the method names the export describes
    """
    return all(getattr(type(obj), name) is getattr(cls, name) for name in names)


def export_mlp(
    seq: nn.Module, prefix: str, arrays: dict[str, np.ndarray], copy: bool
) -> list[dict[str, Any]] | None:
    """The NumPy spec of an MLP (an ``nn.Sequential`` of, or one, Linear / LayerNorm / exact GELU / Identity).

    A Linear stores its weight transposed (``.w``, ``[fan_in, fan_out]``: BLAS reads the transposed view as it
    is) and its bias (``.b``); a LayerNorm its weight and bias; GELU and Identity store nothing.

    :param seq: the network
    :param prefix: the arrays of layer ``i`` are named ``f"{prefix}.{i}.w"`` and ``f"{prefix}.{i}.b"``
    :param arrays: where the arrays are written
    :param copy: copy the weights, or view them (CPU only: the arrays then follow in-place updates)
    :return: one dict per layer, or None if a layer has no NumPy pass
    """
    layers: list[dict[str, Any]] = []
    modules = list(seq) if isinstance(seq, nn.Sequential) else [seq]
    written: dict[str, np.ndarray] = {}
    for i, layer in enumerate(modules):
        name = f"{prefix}.{i}"
        if type(layer) in (nn.Linear, OutputLinear) and layer.bias is not None:
            weight = as_array(layer.weight, copy=False).T  # the transposed view; copied only for an export
            written[name + ".w"] = weight.copy() if copy else weight
            written[name + ".b"] = as_array(layer.bias, copy)
            layers.append({"type": "linear", "name": name})
        elif type(layer) is nn.LayerNorm and layer.elementwise_affine and layer.bias is not None:
            if len(layer.normalized_shape) != 1:
                return None
            written[name + ".w"] = as_array(layer.weight, copy)
            written[name + ".b"] = as_array(layer.bias, copy)
            layers.append({"type": "layer_norm", "name": name, "eps": layer.eps})
        elif type(layer) is nn.GELU and layer.approximate == "none":
            layers.append({"type": "gelu"})
        elif type(layer) is nn.Identity:
            continue
        else:  # another activation, a subclass with its own forward, ...: PyTorch only
            return None
    arrays.update(written)  # nothing is written for a network that has no NumPy pass
    return layers


class EnsembleMLP(nn.Module):
    """``n`` independent MLPs with stacked weights (one parameter per layer, ``[n, fan_in, fan_out]``).

    The members of IVL's two value heads see the same input, so their first layer is one matmul of the shared
    input against the members' weights side by side. After it, each member runs its own ``addmm`` and affine
    ``layer_norm`` on its slice of the stack. This is torch's fastest path for every op, 9-17% faster on the CPU
    than one ``baddbmm`` per layer, which needed a LayerNorm without affine and a broadcast ``addcmul`` after it
    (benchmarks/studies/speed/history.md).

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
        hs: list[th.Tensor] = []
        for i in range(len(self.weights)):
            # The output layer in float32 under bfloat16 autocast (see OutputLinear); the others as autocast says.
            with float32_region(x) if i == last else contextlib.nullcontext():
                if i == 0 and x.dim() == 2:
                    # A shared input meets all members in one wider matmul: [B, in] @ [in, n * out].
                    w, b = self.weights[0], self.biases[0]
                    fan_in, fan_out = w.shape[1], w.shape[2]
                    x_in = upcast(x) if i == last else x
                    wide = th.addmm(b.view(1, -1), x_in, w.permute(1, 0, 2).reshape(fan_in, self.n * fan_out))
                    hs = list(wide.split(fan_out, dim=1))
                else:
                    inputs = list(x) if i == 0 else hs
                    hs = [th.addmm(self.biases[i][m], upcast(h) if i == last else h, self.weights[i][m])
                          for m, h in enumerate(inputs)]
            if i < last:
                hs = [F.gelu(h) for h in hs]
                if self.layer_norm:
                    hs = [
                        F.layer_norm(h, h.shape[-1:], self.ln_weights[i][m, 0], self.ln_biases[i][m, 0])
                        for m, h in enumerate(hs)
                    ]
        return th.stack(hs)

    def export(self, prefix: str, arrays: dict[str, np.ndarray], copy: bool) -> dict[str, Any] | None:
        """The NumPy spec of the ensemble: per layer ``i`` the members' stacked weights ``f"{prefix}.{i}.w"``
        (``[n, fan_in, fan_out]``), biases ``.b`` (``[n, 1, fan_out]``) and, with LayerNorm, ``.ln_w`` / ``.ln_b``
        (``[n, 1, fan_out]``); GELU after every hidden layer, then the LayerNorm (eps 1e-5, ``F.layer_norm``'s).

        :param prefix: prefix of the array names
        :param arrays: where the arrays are written
        :param copy: copy the weights, or view them (CPU only: the arrays then follow in-place updates)
        :return: the spec, or None if ``forward`` is not this class's
        """
        if not describes(self, EnsembleMLP, "forward"):
            return None  # a subclass computes something else
        for i in range(len(self.weights)):
            name = f"{prefix}.{i}"
            arrays[name + ".w"] = as_array(self.weights[i], copy)
            arrays[name + ".b"] = as_array(self.biases[i], copy)
            if self.layer_norm and i < len(self.ln_weights):
                arrays[name + ".ln_w"] = as_array(self.ln_weights[i], copy)
                arrays[name + ".ln_b"] = as_array(self.ln_biases[i], copy)
        return {"type": "ensemble", "name": prefix, "n": self.n, "depth": len(self.weights),
                "layer_norm": self.layer_norm, "eps": 1e-5}


class GoalRep(nn.Module):
    """HIQL's goal representation ``phi(s, g) = sqrt(d) * h / ||h||``, ``h = MLP([s; g])``.

    :param obs_dim: state features
    :param goal_dim: goal features
    :param hidden: hidden widths
    :param rep_dim: ``d``, the representation size
    :param layer_norm: LayerNorm in the MLP
    """

    def __init__(
        self, obs_dim: int, goal_dim: int, hidden: Sequence[int], rep_dim: int, layer_norm: bool = True
    ) -> None:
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
