"""One gradient update of an offline algorithm, and how it is made cheap: the summed losses (compiled where that
pays), the backward pass and clipping, the optimiser step, the target networks' Polyak update and the averaged
weights' update (:mod:`.averaging`), at the run's matmul precision and autocast.

:class:`GradientUpdate` is the base that :class:`~.offline_algorithm.OfflineGoalAlgorithm` builds on: the training
loop, the data, logging and saving live there; an algorithm fills in :meth:`GradientUpdate.compute_losses` and
:meth:`GradientUpdate.target_networks`.
"""

from __future__ import annotations

import warnings
from typing import Any

import torch as th

from sb3_nfhiql.common.algorithm import allocator, averaging
from sb3_nfhiql.common.nn.networks import polyak_update
from sb3_nfhiql.common.nn.precision import training_autocast
from sb3_nfhiql.common.utils import float32_matmul_precision

# A learn() call this long compiles the losses by default, where compiling pays: compilation costs ~40 s on a
# 2-core CPU. On the CPU it pays only for small layers, where per-operator overhead dominates (NF-HIQL at the
# CPU sizes, 256 x 256 activations: 9% faster); at OGBench's sizes (1024 x 512) inductor's fused kernels run
# slower than eager PyTorch's (14-28% slower steps, benchmarks/studies/speed/history.md).
COMPILE_MIN_STEPS = 20_000
# batch_size x the widest layer, in elements, up to which the CPU compiles by default.
COMPILE_MAX_CPU_ACTIVATION = 2**17


class GradientUpdate:
    """The update step of an offline algorithm (a base of
    :class:`~sb3_nfhiql.common.algorithm.offline_algorithm.OfflineGoalAlgorithm`, whose attributes it reads:
    ``policy``, ``sampler``, ``batch_size``, ``precision``, ``matmul_precision``, ``compile_losses``,
    ``max_grad_norm``, ``keep_freed_memory``, ``averaged_policy``, ``ema_decay``, ``num_timesteps``)."""

    _loss_fn: Any | None

    def compute_losses(self, batch: Any) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        """The summed loss of one batch and detached tensors to log."""
        raise NotImplementedError

    def target_networks(self) -> list[tuple[th.nn.Module, th.nn.Module]]:
        """``(online, target)`` pairs updated by Polyak averaging after each step."""
        return []

    def train_step(self) -> dict[str, th.Tensor]:
        """One gradient step on a fresh batch; returns detached tensors for logging (read only when logging).

        Only the step runs at ``matmul_precision``: callbacks (evaluation, saving) see torch's own setting."""
        if self.keep_freed_memory and self.device.type == "cpu":
            allocator.keep_freed_memory()  # once per process; a flag test afterwards
        with float32_matmul_precision(self.matmul_precision):
            return self._train_step()

    def _train_step(self) -> dict[str, th.Tensor]:
        assert self.sampler is not None
        if not self.policy.training:
            # A callback's predict() (evaluation) switches to eval mode; training-only behaviour (the flows'
            # target noise) must come back for the next step.
            self.policy.set_training_mode(True)
        compiled = self._loss_fn is not None
        loss_fn = self._loss_fn if compiled else self.compute_losses
        try:
            with training_autocast(self.precision, self.device):
                loss, info = loss_fn(self.sampler.sample(self.batch_size))
        except Exception as e:  # noqa: BLE001 - a compiler failure must not end a run
            # An eager step's error is the error itself. (`loss_fn is self.compute_losses` was never true: each
            # attribute access makes a new bound method, so every error was retried until RecursionError.)
            if not compiled:
                raise
            warnings.warn(f"torch.compile of the losses failed ({type(e).__name__}: {e}); continuing in eager mode")
            self._loss_fn = None
            return self._train_step()
        self._clip_and_step(loss)
        for online, target in self.target_networks():
            polyak_update(list(online.parameters()), list(target.parameters()), self.tau)
        if self.averaged_policy is not None:
            averaging.update_average(self.averaged_policy, self.policy, self.ema_decay, self.num_timesteps + 1)
        return info

    def _compile_pays(self, steps: int) -> bool:
        """The default of ``compile_losses``: long runs, on CUDA or with small layers on the CPU."""
        if steps < COMPILE_MIN_STEPS:
            return False
        if self.device.type != "cpu":
            return True
        widest = max((max(p.shape[-2:]) for p in self.policy.parameters() if p.dim() >= 2), default=0)
        return self.batch_size * widest <= COMPILE_MAX_CPU_ACTIVATION

    def _maybe_compile(self, steps: int) -> None:
        wanted = self.compile_losses if self.compile_losses is not None else self._compile_pays(steps)
        if wanted and self._loss_fn is None:
            self._loss_fn = th.compile(self.compute_losses)
        elif not wanted:
            self._loss_fn = None

    def _clip_and_step(self, loss: th.Tensor) -> None:
        opt = self.policy.optimizer
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if self.max_grad_norm is not None:
            th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
        opt.step()
