"""Conditional RealNVP: ``x = f(u; c)``, ``u ~ N(0, I)``, exact ``log pi(x | c)`` (docs/DESIGN.md).

The flow is a list of small bijections, each with one job, all sharing one interface:
``forward(u, features) -> (x, log|det dx/du|)`` (the sampling direction) and
``inverse(x, features) -> (u, log|det du/dx|)`` (the density direction).
No transform looks at tensor values on the host (no ``.item()``, no ``nonzero()``), so nothing synchronises
with a GPU; the coupling split is a fixed slice and permutations are index buffers.

Each transform also exports itself for the NumPy runtime (:mod:`sb3_nfhiql.common.export.runtime`), next to its
``forward``: ``export(prefix, arrays, copy)`` writes its arrays under ``prefix`` and returns its JSON-able spec, or
None where the runtime cannot run it (the policy then stays with PyTorch).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn
from torch.nn import functional as F

from sb3_nfhiql.common.nn.heads import ConditionalHead, standard_normal_log_prob
from sb3_nfhiql.common.nn.networks import as_array, describes, export_mlp, mlp
from sb3_nfhiql.common.nn.precision import float32_region

PERMUTATIONS = ("reverse", "random", "lu")


class AffineCoupling(nn.Module):
    """``x_b = u_b * exp(s) + t`` with ``(t, s) = net([u_a, features])``; ``x_a = u_a``.

    The first ``dim // 2`` coordinates are kept (``a``), the rest are transformed (``b``). With ``dim = 1``
    nothing is kept and the coupling is an affine map conditioned on the features only.
    The log-scale is soft-clamped, ``s = b * tanh(s_raw / b)``: smooth, and a bound on how fast one step can
    shrink the density. The last layer of ``net`` starts at zero, so the coupling starts as the identity.

    :param dim: dimension of ``x``
    :param features: dimension of the context features fed to every coupling
    :param hidden: widths of the coupling net
    :param activation: activation class
    :param layer_norm: LayerNorm in the coupling net
    :param log_scale_bound: ``b`` of the soft clamp; ``None`` leaves the log-scale unbounded
    """

    def __init__(
        self,
        dim: int,
        features: int,
        hidden: Sequence[int],
        activation: type[nn.Module],
        layer_norm: bool,
        log_scale_bound: float | None,
    ) -> None:
        super().__init__()
        self.split = dim // 2
        self.net = mlp(
            self.split + features, hidden, 2 * (dim - self.split), activation, layer_norm,
            zero_last=True, reference_init=False,
        )
        self.log_scale_bound = log_scale_bound
        self.register_buffer("last_max_log_scale", torch.zeros(()), persistent=False)

    def shift_and_log_scale(self, kept: Tensor, features: Tensor) -> tuple[Tensor, Tensor]:
        """Shift and (clamped) log-scale of the transformed coordinates, each ``[B, dim - dim // 2]``."""
        shift, log_scale = self.net(torch.cat([kept, features], -1)).chunk(2, -1)  # float32: net ends in OutputLinear
        if self.log_scale_bound is not None:
            log_scale = self.log_scale_bound * torch.tanh(log_scale / self.log_scale_bound)
        if self.training and log_scale.numel():  # logged in training only; an empty batch has no maximum
            self.last_max_log_scale = log_scale.detach().abs().amax()
        return shift, log_scale

    def forward(self, u: Tensor, features: Tensor) -> tuple[Tensor, Tensor]:
        kept, rest = u[:, : self.split], u[:, self.split :]
        shift, log_scale = self.shift_and_log_scale(kept, features)
        return torch.cat([kept, rest * log_scale.exp() + shift], -1), log_scale.sum(-1)

    def inverse(self, x: Tensor, features: Tensor) -> tuple[Tensor, Tensor]:
        kept, rest = x[:, : self.split], x[:, self.split :]
        shift, log_scale = self.shift_and_log_scale(kept, features)
        return torch.cat([kept, (rest - shift) * torch.exp(-log_scale)], -1), -log_scale.sum(-1)

    def export(self, prefix: str, arrays: dict[str, np.ndarray], copy: bool) -> dict[str, Any] | None:
        """The coupling's split, log-scale bound and net (arrays ``f"{prefix}.{i}.w"``, ``.b``) as a NumPy spec.

        :param prefix: prefix of the array names
        :param arrays: where the arrays are written
        :param copy: copy the weights, or view them (CPU only: the arrays then follow in-place updates)
        :return: the spec, or None if the net has a layer the runtime lacks or ``forward`` is not this class's
        """
        if not describes(self, AffineCoupling, "forward", "shift_and_log_scale"):
            return None  # a subclass computes another coupling
        net = export_mlp(self.net, prefix, arrays, copy)
        if net is None:
            return None
        return {"type": "coupling", "split": self.split, "bound": self.log_scale_bound, "net": net}


class Permutation(nn.Module):
    """Fixed reordering ``x = u[:, order]`` (volume preserving).

    :param order: a permutation of ``range(dim)``
    """

    def __init__(self, order: Tensor) -> None:
        super().__init__()
        self.register_buffer("order", order.clone())
        self.register_buffer("inverse_order", torch.argsort(order))

    def forward(self, u: Tensor, features: Tensor) -> tuple[Tensor, Tensor]:
        return u.index_select(-1, self.order), u.new_zeros(u.shape[0])

    def inverse(self, x: Tensor, features: Tensor) -> tuple[Tensor, Tensor]:
        return x.index_select(-1, self.inverse_order), x.new_zeros(x.shape[0])

    def export(self, prefix: str, arrays: dict[str, np.ndarray], copy: bool) -> dict[str, Any] | None:
        """The order (``f"{prefix}.order"``) as a NumPy spec; the runtime turns the reversal into a view.

        :param prefix: prefix of the array names
        :param arrays: where the arrays are written
        :param copy: copy the order, or view it
        :return: the spec, or None if ``forward`` is not this class's
        """
        if not describes(self, Permutation, "forward"):
            return None
        arrays[prefix + ".order"] = as_array(self.order, copy)
        return {"type": "permutation", "name": prefix}


class LULinear(nn.Module):
    """Learned invertible mixing ``u = P L U x`` (Glow / the paper authors' blocks).

    ``P`` is a fixed permutation, ``L`` unit lower triangular, ``U`` upper triangular with diagonal
    ``exp(log_diag)``, so ``log|det| = sum(log_diag)`` costs nothing. The density direction (training) is the
    matrix product; sampling solves two triangular systems. Starts at ``P`` (volume preserving).

    :param dim: dimension of ``x``
    :param order: the permutation ``P``: ``(P y)_i = y_{order[i]}``
    """

    #: :meth:`export` writes an array derived from the parameters (a copy even with ``copy=False``): a NumPy
    #: engine on views of the weights watches the parameters' versions to know when to export again.
    export_derives_arrays = True

    def __init__(self, dim: int, order: Tensor) -> None:
        super().__init__()
        self.lower = nn.Parameter(torch.zeros(dim, dim))
        self.upper = nn.Parameter(torch.zeros(dim, dim))
        self.log_diag = nn.Parameter(torch.zeros(dim))
        self.register_buffer("order", order.clone())
        self.register_buffer("inverse_order", torch.argsort(order))
        self.register_buffer("eye", torch.eye(dim), persistent=False)

    def factors(self) -> tuple[Tensor, Tensor]:
        """``L`` and ``U``, both ``[dim, dim]``."""
        return self.lower.tril(-1) + self.eye, self.upper.triu(1) + torch.diag(self.log_diag.exp())

    def forward(self, u: Tensor, features: Tensor) -> tuple[Tensor, Tensor]:
        with float32_region(u):
            lower, upper = self.factors()
            y = u.index_select(-1, self.inverse_order)
            # row vectors: solve x @ U^T @ L^T = y, one triangular system at a time
            z = torch.linalg.solve_triangular(lower.T, y, upper=True, left=False, unitriangular=True)
            x = torch.linalg.solve_triangular(upper.T, z, upper=False, left=False)
        return x, (-self.log_diag.sum()).expand(u.shape[0])

    def inverse(self, x: Tensor, features: Tensor) -> tuple[Tensor, Tensor]:
        with float32_region(x):  # a [dim, dim] product: bfloat16 would only cost accuracy
            lower, upper = self.factors()
            u = (x @ (lower @ upper).T).index_select(-1, self.order)
        return u, self.log_diag.sum().expand(x.shape[0])

    def export(self, prefix: str, arrays: dict[str, np.ndarray], copy: bool) -> dict[str, Any] | None:
        """The mixing as one matrix ``f"{prefix}.m"``, always a derived copy (see :attr:`export_derives_arrays`).

        ``forward``: ``x`` solves ``x (L U)^T = u[P^-1]``, i.e. ``x = u[:, P^-1] @ M`` with ``M = ((L U)^T)^-1``,
        and ``u[:, P^-1] @ M = u @ M[P]``: one matrix product at run time, inverted in float64.

        :param prefix: prefix of the array names
        :param arrays: where the array is written
        :param copy: ignored: the matrix is computed, never a view
        :return: the spec, or None if ``forward`` is not this class's
        """
        if not describes(self, LULinear, "forward", "factors"):
            return None
        with torch.no_grad():
            lower, upper = self.factors()
            m = torch.linalg.inv((lower @ upper).T.double())[self.order].float()
        arrays[prefix + ".m"] = m.cpu().numpy()
        return {"type": "lu", "name": prefix}


class TanhSquash(nn.Module):
    """``x = tanh(y)`` onto ``(-1, 1)``; the inverse clips to ``+-(1 - eps)`` so boundary targets stay finite.

    :param eps: distance from +-1 at which inputs of the inverse are clipped
    """

    def __init__(self, eps: float = 1e-6) -> None:
        super().__init__()
        self.eps = eps

    def forward(self, y: Tensor, features: Tensor) -> tuple[Tensor, Tensor]:
        # log(1 - tanh(y)^2) written without the cancellation of 1 - tanh^2 for large |y|
        log_det = 2.0 * (math.log(2.0) - y - F.softplus(-2.0 * y))
        return torch.tanh(y), log_det.sum(-1)

    def inverse(self, x: Tensor, features: Tensor) -> tuple[Tensor, Tensor]:
        x = x.clamp(-1.0 + self.eps, 1.0 - self.eps)
        return torch.atanh(x), -torch.log1p(-x.square()).sum(-1)

    def export(self, prefix: str, arrays: dict[str, np.ndarray], copy: bool) -> dict[str, Any] | None:
        """``tanh`` as a NumPy spec (no arrays).

        :param prefix: unused (no arrays)
        :param arrays: unused
        :param copy: unused
        :return: the spec, or None if ``forward`` is not this class's
        """
        if not describes(self, TanhSquash, "forward"):
            return None
        return {"type": "tanh"}


class ConditionalRealNVP(ConditionalHead):
    """Conditional RealNVP ``x = f(u; c)``, ``u ~ N(0, I)``: K affine couplings with mixing in between.

    Order, from ``u`` to ``x``: ``coupling_1, mix_1, coupling_2, ..., coupling_K`` (then ``tanh`` if ``squash``).
    Every coupling reads the same context features: the raw context, or the output of one context encoder
    MLP shared by all couplings. The flow starts as the identity (``log_prob`` = standard normal).

    Mixing between couplings (``permutation``):
    - "reverse": reverse the coordinates; every coordinate is transformed by one of any two successive couplings;
    - "random": a fixed random permutation (seeded by ``seed``) that still moves every kept coordinate into the
      transformed half of the next coupling (so no coordinate is left untouched);
    - "lu": a learned :class:`LULinear` whose fixed ``P`` is the reversal.

    :param dim: dimension of ``x``
    :param context_dim: dimension of the context
    :param n_couplings: number K of affine couplings
    :param hidden: widths of each coupling net
    :param activation: activation class of all MLPs
    :param permutation: "reverse", "random" or "lu"
    :param log_scale_bound: soft clamp ``b`` of the log-scales (``None``: unbounded)
    :param context_encoder: hidden widths of the shared context encoder (empty: raw context)
    :param context_features: output width of the encoder, a linear layer after ``context_encoder``
        (``None``: the last hidden layer's activations are the features)
    :param layer_norm: LayerNorm in the coupling nets and the encoder
    :param squash: tanh-squash the output onto ``(-1, 1)``
    :param squash_eps: clip of the targets before ``atanh``
    :param noise_std: see :class:`ConditionalHead`
    :param deterministic_strategy: see :class:`ConditionalHead`
    :param n_samples: see :class:`ConditionalHead`
    :param best_of_n_temperature: see :class:`ConditionalHead`
    :param deterministic_temperature: see :class:`ConditionalHead`
    :param seed: seed of the "random" permutations (parameters use the global RNG)
    :param denoise: see :class:`ConditionalHead`
    """

    def __init__(
        self,
        dim: int,
        context_dim: int,
        n_couplings: int = 4,
        hidden: Sequence[int] = (256, 256),
        activation: type[nn.Module] = nn.GELU,
        permutation: str = "reverse",
        log_scale_bound: float | None = 2.0,
        context_encoder: Sequence[int] = (),
        context_features: int | None = None,
        layer_norm: bool = False,
        squash: bool = False,
        squash_eps: float = 1e-6,
        noise_std: float = 0.0,
        deterministic_strategy: str = "zero",
        n_samples: int = 16,
        best_of_n_temperature: float = 1.0,
        deterministic_temperature: float = 0.5,
        seed: int = 0,
        denoise: bool = False,
    ) -> None:
        super().__init__(
            dim, context_dim, noise_std, deterministic_strategy, n_samples, best_of_n_temperature,
            deterministic_temperature, denoise,
        )
        if permutation not in PERMUTATIONS:
            raise ValueError(f"unknown permutation {permutation!r}, expected one of {PERMUTATIONS}")
        if n_couplings < 1:
            raise ValueError(f"n_couplings must be >= 1, got {n_couplings}")
        if log_scale_bound is not None and log_scale_bound <= 0:
            raise ValueError(f"log_scale_bound must be > 0 or None, got {log_scale_bound}")
        self.permutation = permutation
        self.squash = squash

        if context_encoder or context_features is not None:
            self.context_encoder = mlp(
                context_dim, context_encoder, context_features, activation, layer_norm, reference_init=False
            )
            features = context_features if context_features is not None else context_encoder[-1]
        else:
            self.context_encoder = nn.Identity()
            features = context_dim

        generator = torch.Generator().manual_seed(seed)
        transforms: list[nn.Module] = []
        for k in range(n_couplings):
            if k > 0:
                transforms.append(self._mixing(dim, permutation, generator))
            transforms.append(AffineCoupling(dim, features, hidden, activation, layer_norm, log_scale_bound))
        if squash:
            transforms.append(TanhSquash(squash_eps))
        self.transforms = nn.ModuleList(transforms)

    @staticmethod
    def _mixing(dim: int, permutation: str, generator: torch.Generator) -> nn.Module:
        reverse = torch.arange(dim - 1, -1, -1)
        if permutation == "reverse":
            return Permutation(reverse)
        if permutation == "lu":
            return LULinear(dim, reverse)
        # The next coupling keeps positions [0, dim // 2): fill them only with coordinates this coupling
        # transformed, so every coordinate is transformed by one of two successive couplings.
        split = dim // 2
        transformed = split + torch.randperm(dim - split, generator=generator)
        rest = torch.cat([torch.arange(split), transformed[split:]])
        rest = rest[torch.randperm(rest.numel(), generator=generator)]
        return Permutation(torch.cat([transformed[:split], rest]))

    def forward_transform(self, u: Tensor, context: Tensor) -> tuple[Tensor, Tensor]:
        """``x = f(u; c)`` and ``log|det df/du|``.

        :param u: ``[B, dim]`` base sample
        :param context: ``[B, context_dim]``
        :return: ``x`` ``[B, dim]`` and the log-determinant ``[B]``
        """
        features = self.context_encoder(context)
        log_det = u.new_zeros(u.shape[0])
        for transform in self.transforms:
            u, step = transform(u, features)
            log_det = log_det + step
        return u, log_det

    def inverse_transform(self, x: Tensor, context: Tensor) -> tuple[Tensor, Tensor]:
        """``u = f^-1(x; c)`` and ``log|det df^-1/dx|``.

        :param x: ``[B, dim]`` target
        :param context: ``[B, context_dim]``
        :return: ``u`` ``[B, dim]`` and the log-determinant ``[B]``
        """
        features = self.context_encoder(context)
        log_det = x.new_zeros(x.shape[0])
        for transform in reversed(self.transforms):
            x, step = transform.inverse(x, features)
            log_det = log_det + step
        return x, log_det

    def _log_prob(self, x: Tensor, context: Tensor) -> Tensor:
        u, log_det = self.inverse_transform(x, context)
        return standard_normal_log_prob(u) + log_det

    def sample_and_log_prob(self, context: Tensor, temperature: float = 1.0) -> tuple[Tensor, Tensor]:
        u = temperature * torch.randn(context.shape[0], self.dim, dtype=context.dtype, device=context.device)
        x, log_det = self.forward_transform(u, context)
        return x, standard_normal_log_prob(u) - log_det

    def _zero(self, context: Tensor) -> Tensor:
        return self.forward_transform(context.new_zeros(context.shape[0], self.dim), context)[0]

    def push(self, u: Tensor, context: Tensor) -> tuple[Tensor, Tensor]:
        x, log_det = self.forward_transform(u, context)
        return x, standard_normal_log_prob(u) - log_det

    def export(self, prefix: str, arrays: dict[str, np.ndarray], copy: bool) -> dict[str, Any] | None:
        """``f(0; c)`` as a NumPy spec: the context encoder (``f"{prefix}.enc.*"``) and each transform ``k``
        (``f"{prefix}.t{k}.*"``), in order from ``u`` to ``x``.

        :param prefix: prefix of the array names
        :param arrays: where the arrays are written
        :param copy: copy the weights, or view them (CPU only: the arrays then follow in-place updates)
        :return: the spec, or None for a strategy the runtime lacks ("best_of_n", "temperature") or a part it lacks
        """
        strategy = self._runtime_strategy(ConditionalRealNVP)
        if strategy is None or not describes(self, ConditionalRealNVP, "forward_transform"):
            return None
        written: dict[str, np.ndarray] = {}
        encoder = export_mlp(self.context_encoder, f"{prefix}.enc", written, copy)
        transforms = []
        for k, transform in enumerate(self.transforms):
            export = getattr(transform, "export", None)  # a transform from elsewhere may have none
            transforms.append(export(f"{prefix}.t{k}", written, copy) if export is not None else None)
        if encoder is None or any(t is None for t in transforms):
            return None
        spec = {"type": "flow", "strategy": strategy, "dim": self.dim, "encoder": encoder, "transforms": transforms}
        if strategy == "mode":  # a constant of the head (fixed seed), always a copy
            written[f"{prefix}.points"] = self.mode_points(self.n_samples, self.best_of_n_temperature).numpy()
            spec["points"] = f"{prefix}.points"
        arrays.update(written)
        return spec

    def max_log_scale(self) -> Tensor:
        """Largest ``|log-scale|`` of the couplings in the last pass (and of the LU diagonals), detached."""
        scales = [t.last_max_log_scale for t in self.transforms if isinstance(t, AffineCoupling)]
        scales += [t.log_diag.detach().abs().amax() for t in self.transforms if isinstance(t, LULinear)]
        return torch.stack(scales).amax()
