"""Conditional density heads ``pi(x | context)`` for the two NF-HIQL policies.

A head is a density over ``x`` (an action or a subgoal) that can be evaluated exactly (``log_prob``) and sampled
with the reparameterisation trick. The algorithm code only talks to :class:`ConditionalHead`, so a flow
(:class:`sb3_nfhiql.common.nn.flows.ConditionalRealNVP`) and the HIQL Gaussian (:class:`DiagGaussianHead`) are
interchangeable.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from sb3_nfhiql.common.export.runtime import RUNTIME_STRATEGIES
from sb3_nfhiql.common.nn.networks import OutputLinear, describes, export_mlp, mlp, reference_init_

DETERMINISTIC_STRATEGIES = ("zero", "mode", "best_of_n", "temperature")
# Seed of the fixed base points of the "mode" strategy: the same points in every process, so that a deterministic
# predict gives the same action for the same observation, in PyTorch and in the NumPy runtime.
MODE_POINTS_SEED = 20261215
_LOG_2PI = math.log(2.0 * math.pi)


def standard_normal_log_prob(u: Tensor) -> Tensor:
    """``log N(u; 0, I)`` summed over the last dimension."""
    return -0.5 * (u.square().sum(-1) + u.shape[-1] * _LOG_2PI)


class ConditionalHead(nn.Module, ABC):
    """Base class of a conditional density ``pi(x | context)`` over ``R^dim`` (batch first).

    ``log_prob`` values returned by the sampling methods are always the density of the head itself
    (temperature 1), also when the sample was drawn at another temperature: this is what best-of-N ranks by.

    :param dim: dimension of ``x``
    :param context_dim: dimension of the context
    :param noise_std: std of the Gaussian noise added to the targets in ``log_prob`` in training mode.
        It keeps a density from collapsing onto degenerate targets (phi on a sphere, actions at +-1):
        docs/DESIGN.md, "Target noise".
    :param deterministic_strategy: default of :meth:`deterministic`: "zero", "best_of_n" or "temperature"
    :param n_samples: number of candidates of "best_of_n"
    :param best_of_n_temperature: temperature the "best_of_n" candidates are drawn at
    :param deterministic_temperature: temperature of the "temperature" strategy
    :param denoise: stochastic predictions (:meth:`predict_sample`) take one Tweedie step
        ``x + noise_std^2 * grad_x log pi(x | c)``: the head models actions blurred by the target noise, and the
        step moves a sample to the mean of the clean action given the blurred one (docs/DESIGN.md, "Target noise")
    """

    def __init__(
        self,
        dim: int,
        context_dim: int,
        noise_std: float = 0.0,
        deterministic_strategy: str = "zero",
        n_samples: int = 16,
        best_of_n_temperature: float = 1.0,
        deterministic_temperature: float = 0.5,
        denoise: bool = False,
    ) -> None:
        super().__init__()
        if dim < 1:
            raise ValueError(f"dim must be >= 1, got {dim}")
        if noise_std < 0:
            raise ValueError(f"noise_std must be >= 0, got {noise_std}")
        if n_samples < 1:
            raise ValueError(f"n_samples must be >= 1, got {n_samples}")
        if not isinstance(denoise, (bool, np.bool_)):
            raise ValueError(f"denoise: expected True or False, found {denoise!r}")
        self._check_strategy(deterministic_strategy)
        self.dim = dim
        self.context_dim = context_dim
        self.noise_std = float(noise_std)
        self.deterministic_strategy = deterministic_strategy
        self.n_samples = n_samples
        self.best_of_n_temperature = float(best_of_n_temperature)
        self.deterministic_temperature = float(deterministic_temperature)
        self.denoise = bool(denoise)

    @staticmethod
    def _check_strategy(strategy: str) -> None:
        if strategy not in DETERMINISTIC_STRATEGIES:
            raise ValueError(f"unknown deterministic strategy {strategy!r}, expected one of {DETERMINISTIC_STRATEGIES}")

    # --- what a concrete head implements ---------------------------------------------------------------------
    @abstractmethod
    def _log_prob(self, x: Tensor, context: Tensor) -> Tensor:
        """Exact ``log pi(x | context)``, shape ``[B]``, without target noise."""

    @abstractmethod
    def sample_and_log_prob(self, context: Tensor, temperature: float = 1.0) -> tuple[Tensor, Tensor]:
        """Reparameterised sample drawn at ``temperature`` and its log-density under the head.

        :param context: ``[B, context_dim]``
        :param temperature: scale of the base noise; 0 gives the "zero" action
        :return: ``x`` ``[B, dim]`` and ``log pi(x | context)`` ``[B]``
        """

    @abstractmethod
    def _zero(self, context: Tensor) -> Tensor:
        """The sample of base noise ``u = 0`` (the mean for a Gaussian)."""

    def push(self, u: Tensor, context: Tensor) -> tuple[Tensor, Tensor]:
        """``x = f(u; c)`` for given base points and ``log pi(x | c)``, both per row (for the "mode" strategy).

        :param u: ``[B, dim]`` base points
        :param context: ``[B, context_dim]``
        """
        raise NotImplementedError(f"{type(self).__name__} has no push; it cannot use the 'mode' strategy")

    def mode_points(self, n: int, spread: float) -> Tensor:
        """The fixed base points of the "mode" strategy, ``[n, dim]``: ``u = 0`` first, then ``n - 1`` draws of
        ``spread * N(0, I)`` from a generator with a fixed seed (the same points in every process)."""
        generator = torch.Generator().manual_seed(MODE_POINTS_SEED + self.dim)
        points = torch.randn(max(n - 1, 0), self.dim, generator=generator, dtype=torch.float64) * spread
        return torch.cat([torch.zeros(1, self.dim, dtype=torch.float64), points]).float()

    def _mode(self, context: Tensor) -> Tensor:
        n, batch = self.n_samples, context.shape[0]
        cache = self.__dict__.get("_mode_points_cache")
        if cache is None or cache[0] != (n, self.best_of_n_temperature) or cache[1].device != context.device:
            cache = (
                (n, self.best_of_n_temperature),
                self.mode_points(n, self.best_of_n_temperature).to(context.device),
            )
            self.__dict__["_mode_points_cache"] = cache
        u = cache[1].to(context.dtype).repeat_interleave(batch, dim=0)  # [n * B, dim], point-major
        x, log_p = self.push(u, context.repeat(n, 1))
        best = log_p.view(n, batch).argmax(0)  # the first point wins ties: u = 0
        return x.view(n, batch, self.dim).gather(0, best.view(1, -1, 1).expand(1, -1, self.dim)).squeeze(0)

    @abstractmethod
    def max_log_scale(self) -> Tensor:
        """Largest absolute log-scale of the head (scalar tensor, detached), for monitoring."""

    # --- shared behaviour ------------------------------------------------------------------------------------
    def log_prob(self, x: Tensor, context: Tensor) -> Tensor:
        """``log pi(x | context)``, shape ``[B]``; in training mode with ``noise_std > 0``, of noisy targets.

        :param x: ``[B, dim]``
        :param context: ``[B, context_dim]``
        """
        if self.training and self.noise_std > 0:
            x = x + self.noise_std * torch.randn_like(x)
        return self._log_prob(x, context)

    def sample(self, context: Tensor, temperature: float = 1.0) -> Tensor:
        """Reparameterised sample ``[B, dim]`` (gradients reach the parameters).

        :param context: ``[B, context_dim]``
        :param temperature: scale of the base noise
        """
        return self.sample_and_log_prob(context, temperature)[0]

    def denoised(self, x: Tensor, context: Tensor) -> Tensor:
        """One Tweedie step ``x + noise_std^2 * grad_x log pi(x | c)`` (no gradient reaches the parameters).

        Trained on targets ``a + noise_std * eps``, the head is the density of blurred actions; for that density
        the step gives ``E[a | blurred = x]`` (Tweedie's formula), the clean action the sample most likely blurs.

        :param x: ``[B, dim]`` outputs of the head
        :param context: ``[B, context_dim]``
        """
        with torch.enable_grad():
            point = x.detach().requires_grad_(True)
            (score,) = torch.autograd.grad(self._log_prob(point, context.detach()).sum(), point)
        return (x + self.noise_std**2 * score).detach()

    def predict_sample(self, context: Tensor, temperature: float = 1.0) -> Tensor:
        """A stochastic prediction ``[B, dim]``: a sample at ``temperature``, denoised where ``denoise`` is set.

        :param context: ``[B, context_dim]``
        :param temperature: scale of the base noise
        """
        x = self.sample(context, temperature)
        return self.denoised(x, context) if self.denoise and self.noise_std > 0 else x

    def _candidates(self, context: Tensor, n: int, temperature: float) -> tuple[Tensor, Tensor]:
        """``n`` samples per context row, shaped ``[n, B, dim]`` and ``[n, B]``."""
        batch = context.shape[0]
        x, log_p = self.sample_and_log_prob(context.repeat(n, 1), temperature)
        return x.view(n, batch, self.dim), log_p.view(n, batch)

    def deterministic(self, context: Tensor, strategy: str | None = None) -> Tensor:
        """A single "greedy" output per context row, ``[B, dim]``.

        - "zero": push ``u = 0`` through the head (the mean for a Gaussian; not the mode of a flow);
        - "mode": of ``n_samples`` FIXED base points (``u = 0`` and ``n_samples - 1`` points of spread
          ``best_of_n_temperature``, the same in every call), the output of highest log-density, per row: a
          reproducible search for the mode (for a Gaussian, the mean);
        - "best_of_n": of ``n_samples`` candidates drawn at ``best_of_n_temperature``, the one of highest
          log-density, chosen per row;
        - "temperature": one sample at ``deterministic_temperature``.

        :param context: ``[B, context_dim]``
        :param strategy: overrides the strategy given to the constructor
        """
        strategy = self.deterministic_strategy if strategy is None else strategy
        self._check_strategy(strategy)
        if strategy == "zero":
            return self._zero(context)
        if strategy == "mode":
            return self._mode(context)
        if strategy == "temperature":
            return self.sample(context, self.deterministic_temperature)
        x, log_p = self._candidates(context, self.n_samples, self.best_of_n_temperature)
        best = log_p.argmax(0)  # [B]
        return x.gather(0, best.view(1, -1, 1).expand(1, -1, self.dim)).squeeze(0)

    # --- the NumPy runtime ---------------------------------------------------------------------------------------
    def export(self, prefix: str, arrays: dict[str, np.ndarray], copy: bool) -> dict[str, Any] | None:
        """The NumPy spec of :meth:`deterministic` (its arrays written into ``arrays`` under ``prefix``), or None:
        this head has no NumPy pass and predicts with PyTorch. Concrete heads that have one override this.

        :param prefix: prefix of the array names
        :param arrays: where the arrays are written
        :param copy: copy the weights, or view them (CPU only: the arrays then follow in-place updates)
        """
        return None

    def _runtime_strategy(self, cls: type) -> str | None:
        """The deterministic strategy, for a head spec, where the runtime has it and ``cls`` still owns the
        methods that the export describes; else None.

        :param cls: the class whose ``export`` is running
        """
        if self.deterministic_strategy not in RUNTIME_STRATEGIES:
            return None
        if not describes(self, ConditionalHead, "deterministic") or not describes(self, cls, "_zero"):
            return None  # a subclass changed the deterministic output: the export would describe the old one
        if self.deterministic_strategy == "mode" and not describes(self, cls, "_mode", "push", "mode_points"):
            return None
        return self.deterministic_strategy

    def entropy(self, context: Tensor, n_samples: int = 16) -> Tensor:
        """Monte-Carlo entropy ``-E_{x ~ pi(.|c)}[log pi(x | c)]`` per row, ``[B]`` (differentiable).

        :param context: ``[B, context_dim]``
        :param n_samples: samples per row
        """
        return -self._candidates(context, n_samples, 1.0)[1].mean(0)


class DiagGaussianHead(ConditionalHead):
    """Diagonal Gaussian ``N(mu(c), diag(sigma^2))``, the HIQL actor.

    ``fixed_std=1.0`` (default) reproduces OGBench HIQL's constant std. ``fixed_std=None`` learns a
    state-independent log-std vector, or a state-dependent one (a second output of the trunk) when
    ``state_dependent_std=True``; ``state_dependent_std=True`` takes precedence over ``fixed_std``.

    :param dim: dimension of ``x``
    :param context_dim: dimension of the context
    :param hidden: trunk widths
    :param activation: trunk activation class
    :param state_dependent_std: the log std is an output of the trunk
    :param fixed_std: constant std, or ``None`` to learn it
    :param log_std_bounds: clamp of a learned log std
    :param layer_norm: LayerNorm in the trunk
    :param noise_std: see :class:`ConditionalHead`
    :param deterministic_strategy: see :class:`ConditionalHead`
    :param n_samples: see :class:`ConditionalHead`
    :param best_of_n_temperature: see :class:`ConditionalHead`
    :param deterministic_temperature: see :class:`ConditionalHead`
    :param denoise: see :class:`ConditionalHead`
    """

    def __init__(
        self,
        dim: int,
        context_dim: int,
        hidden: Sequence[int] = (512, 512, 512),
        activation: type[nn.Module] = nn.GELU,
        state_dependent_std: bool = False,
        fixed_std: float | None = 1.0,
        log_std_bounds: tuple[float, float] = (-5.0, 2.0),
        layer_norm: bool = False,
        noise_std: float = 0.0,
        deterministic_strategy: str = "zero",
        n_samples: int = 16,
        best_of_n_temperature: float = 1.0,
        deterministic_temperature: float = 0.5,
        denoise: bool = False,
    ) -> None:
        super().__init__(
            dim, context_dim, noise_std, deterministic_strategy, n_samples, best_of_n_temperature,
            deterministic_temperature, denoise,
        )
        if fixed_std is not None and fixed_std <= 0 and not state_dependent_std:
            raise ValueError(f"fixed_std must be > 0 or None, got {fixed_std}")
        self.state_dependent_std = state_dependent_std
        self.log_std_bounds = (float(log_std_bounds[0]), float(log_std_bounds[1]))
        self.trunk = mlp(context_dim, hidden, None, activation, layer_norm)
        width = hidden[-1] if len(hidden) else context_dim
        # OGBench's GCActor: small output layers, so that the first actions are near 0.
        self.mean_layer = reference_init_(OutputLinear(width, dim), scale=1e-2)
        self.log_std_layer = reference_init_(OutputLinear(width, dim), scale=1e-2) if state_dependent_std else None
        if state_dependent_std or fixed_std is not None:
            self.log_std = None
        else:
            self.log_std = nn.Parameter(torch.zeros(dim))
        fixed = 0.0 if state_dependent_std or fixed_std is None else math.log(fixed_std)
        # a non-persistent buffer follows .to()/.double() but stays out of the state_dict
        self.register_buffer("_fixed_log_std", torch.full((dim,), fixed), persistent=False)
        self.register_buffer("_last_max_log_std", torch.tensor(abs(fixed)), persistent=False)

    def mean_and_log_std(self, context: Tensor) -> tuple[Tensor, Tensor]:
        """Mean ``[B, dim]`` and log std (``[B, dim]`` or ``[dim]``, broadcastable) at ``context``."""
        h = self.trunk(context)
        mean = self.mean_layer(h)  # OutputLinear: float32 also under bf16 autocast
        if self.log_std_layer is not None:
            log_std = self.log_std_layer(h).clamp(*self.log_std_bounds)
            if log_std.numel():  # a shape check, not a tensor value: no host-device sync
                self._last_max_log_std = log_std.detach().abs().amax()
        elif self.log_std is not None:
            log_std = self.log_std.clamp(*self.log_std_bounds)
        else:
            log_std = self._fixed_log_std
        return mean, log_std

    def _log_prob(self, x: Tensor, context: Tensor) -> Tensor:
        mean, log_std = self.mean_and_log_std(context)
        z = (x - mean) * torch.exp(-log_std)
        return standard_normal_log_prob(z) - log_std.expand_as(x).sum(-1)

    def sample_and_log_prob(self, context: Tensor, temperature: float = 1.0) -> tuple[Tensor, Tensor]:
        mean, log_std = self.mean_and_log_std(context)
        z = temperature * torch.randn_like(mean)
        return mean + z * log_std.exp(), standard_normal_log_prob(z) - log_std.expand_as(mean).sum(-1)

    def _zero(self, context: Tensor) -> Tensor:
        return self.mean_layer(self.trunk(context))

    def push(self, u: Tensor, context: Tensor) -> tuple[Tensor, Tensor]:
        mean, log_std = self.mean_and_log_std(context)
        return mean + u * log_std.exp(), standard_normal_log_prob(u) - log_std.expand_as(mean).sum(-1)

    def _mode(self, context: Tensor) -> Tensor:
        return self._zero(context)  # a Gaussian's density peaks at its mean

    def export(self, prefix: str, arrays: dict[str, np.ndarray], copy: bool) -> dict[str, Any] | None:
        """The mean ``mean_layer(trunk(c))`` as a NumPy spec (``"strategy": "zero"``), or None for another
        strategy or a layer the runtime lacks.

        :param prefix: prefix of the array names (``.trunk.*``, ``.mean.*``)
        :param arrays: where the arrays are written
        :param copy: copy the weights, or view them (CPU only: the arrays then follow in-place updates)
        """
        strategy = self._runtime_strategy(DiagGaussianHead)
        if strategy == "mode":
            strategy = "zero"  # the mode of a Gaussian is its mean (DiagGaussianHead._mode)
        if strategy is None:
            return None
        written: dict[str, np.ndarray] = {}
        trunk = export_mlp(self.trunk, f"{prefix}.trunk", written, copy)
        mean = export_mlp(self.mean_layer, f"{prefix}.mean", written, copy)
        if trunk is None or mean is None:
            return None
        arrays.update(written)
        return {"type": "gaussian", "strategy": strategy, "trunk": trunk, "mean": mean}

    def max_log_scale(self) -> Tensor:
        """Largest ``|log std|``: of the parameter/constant, or of the last forward pass when state-dependent."""
        if self.log_std is not None and self.log_std_layer is None:
            return self.log_std.detach().clamp(*self.log_std_bounds).abs().amax()
        return self._last_max_log_std
