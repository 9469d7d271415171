"""What every offline goal-conditioned algorithm of the package shares: spaces from the dataset, a training loop
that counts gradient steps, logging, non-finite checks and atomic saves. The gradient update itself (losses,
compilation, clipping, target and averaged weights) is :mod:`.update`'s."""

from __future__ import annotations

import io
import math
import os
import pathlib
import sys
import time
import warnings
from collections import deque
from collections.abc import Mapping
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common import utils
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from sb3_nfhiql.common.algorithm import averaging
from sb3_nfhiql.common.algorithm.update import GradientUpdate
from sb3_nfhiql.common.checkpoints import save_util
from sb3_nfhiql.common.data import sources
from sb3_nfhiql.common.data.buffers import GoalRelabelSampler, GoalSampling
from sb3_nfhiql.common.data.dataset import GoalDataset
from sb3_nfhiql.common.data.episodes import DatasetWarning, subsample_loaded, training_warnings
from sb3_nfhiql.common.nn.precision import check_precision
from sb3_nfhiql.common.utils import (
    DatasetOnlyEnv,
    GradientStepProgressBar,
    NonFiniteError,
    check_algorithm_arguments,
    check_matmul_precision,
)
from sb3_nfhiql.version import __version__

SelfOffline = TypeVar("SelfOffline", bound="OfflineGoalAlgorithm")


class OfflineGoalAlgorithm(GradientUpdate, BaseAlgorithm):
    """Base class: an SB3 algorithm trained from a :class:`GoalDataset`, one timestep = one gradient step.

    :param policy: policy class or alias
    :param env: optional goal env (Dict observation); training needs none, spaces then come from the dataset
    :param dataset: a :class:`GoalDataset`, or anything :func:`sb3_nfhiql.load_dataset` takes
    :param learning_rate: Adam's learning rate (or a schedule)
    :param batch_size: transitions per gradient step
    :param sampling: the goal mixture
    :param policy_kwargs: extra arguments of the policy
    :param max_grad_norm: clip the global gradient norm (None: no clipping)
    :param compile_losses: ``torch.compile`` :meth:`compute_losses` (None: for ``learn`` calls of at least
        ``COMPILE_MIN_STEPS`` steps, on CUDA, and on the CPU where ``batch_size`` times the widest layer is at
        most ``COMPILE_MAX_CPU_ACTIVATION``, the cases where the ~40 s compilation pays; eager fallback if
        compilation fails)
    :param matmul_precision: float32 matmul precision while training (``torch.set_float32_matmul_precision``):
        ``"medium"`` computes matmuls in bfloat16 on CPUs with AMX/AVX512-BF16 and on CUDA, ``"high"`` in TF32
        on CUDA, ``"highest"`` in float32; None leaves torch's setting. Set for each gradient step only.
    :param precision: ``"fp32"``, or ``"bf16"``: mixed precision, each step's forward pass under
        ``torch.autocast`` to bfloat16 with float32 master weights, optimiser state and density algebra
        (:mod:`sb3_nfhiql.common.nn.precision`); refused on a device without bfloat16 hardware (a CPU needs
        AVX512-BF16 or AMX). Evaluation and ``predict`` always run in float32
    :param ema_decay: act with an exponential moving average of the policy's weights (``averaged_policy``, this
        decay after a warm-up: :mod:`~sb3_nfhiql.common.algorithm.averaging`) in ``predict``, evaluations and
        exports, rather than with the trained weights; None: the trained weights act
    :param keep_freed_memory: on Linux/glibc and the CPU, keep freed memory in the process for reuse from the first
        gradient step on (:func:`sb3_nfhiql.common.algorithm.allocator.keep_freed_memory`, process-wide): the large
        temporaries of a step then stop page-faulting, 7-15% faster at the default sizes; the process keeps its
        peak heap
    :param dataset_kwargs: arguments of ``load_dataset`` when ``dataset`` is a path or a name; next to a loaded
        :class:`GoalDataset`, only ``fraction``, ``num_episodes`` and ``seed`` apply (the rest is a ``TypeError``)
    :param tensorboard_log: TensorBoard folder
    :param verbose: 0 silent, 1 info
    :param device: ``"auto"``, ``"cpu"``, ``"cuda"``
    :param seed: seed of torch, numpy and the sampler
    """

    #: draws the batches :meth:`compute_losses` reads (flat by default; hierarchical algorithms set theirs)
    sampler_class: ClassVar[type[GoalRelabelSampler]] = GoalRelabelSampler

    def __init__(
        self,
        policy: str | type,
        env: GymEnv | str | None,
        dataset: str | os.PathLike | GoalDataset | None,
        learning_rate: float | Schedule,
        batch_size: int,
        sampling: GoalSampling,
        policy_kwargs: dict[str, Any] | None = None,
        max_grad_norm: float | None = None,
        compile_losses: bool | None = None,
        matmul_precision: str | None = None,
        keep_freed_memory: bool = True,
        dataset_kwargs: dict[str, Any] | None = None,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        device: th.device | str = "auto",
        seed: int | None = None,
        precision: str = "fp32",
        ema_decay: float | None = None,
    ) -> None:
        check_matmul_precision(matmul_precision)
        check_precision(precision)
        averaging.check_ema_decay(ema_decay)
        check_algorithm_arguments(
            learning_rate,
            batch_size, max_grad_norm, compile_losses, keep_freed_memory, tensorboard_log, policy_kwargs, verbose, seed
        )
        if dataset is not None and not isinstance(dataset, (GoalDataset, str, os.PathLike)):
            raise TypeError(
                f"dataset: expected a GoalDataset, a path or a dataset name, found {type(dataset).__name__}"
            )
        if dataset_kwargs is not None and not isinstance(dataset_kwargs, Mapping):
            raise TypeError(
                f"dataset_kwargs: expected a dict of load_dataset arguments, found {type(dataset_kwargs).__name__}"
            )
        if isinstance(env, str):
            env = sources.make_env(env)
        super().__init__(
            policy,
            env,
            learning_rate,
            policy_kwargs=policy_kwargs,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            support_multi_env=True,
            seed=seed,
            supported_action_spaces=(spaces.Box,),
        )
        check_precision(precision, self.device)  # the hardware, now that the device is resolved
        self.batch_size = int(batch_size)
        self.sampling = sampling
        self.precision = precision
        self.ema_decay = None if ema_decay is None else float(ema_decay)
        self.averaged_policy: Any | None = None
        self.max_grad_norm = max_grad_norm
        self.compile_losses = compile_losses
        self.matmul_precision = matmul_precision
        self.keep_freed_memory = bool(keep_freed_memory)
        self.package_version = __version__  # saved with the model: which networks a zip holds
        # Random streams saved with a checkpoint (empty: nothing to restore).
        self.sampler_rng_state = th.zeros(0, dtype=th.uint8)
        self.torch_rng_state = th.zeros(0, dtype=th.uint8)
        self._loss_fn: Any | None = None
        self.dataset_kwargs = dict(dataset_kwargs or {})
        # Kept so that a loaded model can reload the same data by name; the data itself is never pickled.
        self.dataset_source = None if dataset is None or isinstance(dataset, GoalDataset) else os.fspath(dataset)
        self.dataset = self._resolve_dataset(dataset, **self.dataset_kwargs)
        self.sampler: GoalRelabelSampler | None = None
        if self.env is None:
            if self.dataset is None:
                # load() fills the spaces in afterwards from the saved data
                self.observation_space = None  # type: ignore[assignment]
                self.action_space = None  # type: ignore[assignment]
            else:
                self.observation_space = self.dataset.observation_space
                self.action_space = self.dataset.action_space
            self.n_envs = 1

    # ---- setup ------------------------------------------------------------------------------------------
    def _setup_model(self) -> None:
        # load() builds the model with no env and no dataset and sets the spaces before calling this: only a model
        # really set up without either has no spaces here (the policy would name the missing action space instead).
        if self.observation_space is None or self.action_space is None:
            raise ValueError(
                f"{type(self).__name__}: expected a dataset (dataset=: a GoalDataset, a path or a dataset name) or an "
                "env (env=) to take the observation and action spaces from, found dataset=None and env=None"
            )
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        self.policy = self.policy_class(
            self.observation_space, self.action_space, self.lr_schedule, **self._policy_args()
        )
        self.policy = self.policy.to(self.device)
        if self.ema_decay is not None:
            self.averaged_policy = averaging.averaged_copy(self.policy)
        if isinstance(self.dataset, GoalDataset):
            # Resolved already: by __init__ (dataset_kwargs applied), or given to load() as it is.
            self._attach_dataset(self.dataset)
        elif self.dataset is not None:  # a path or a name given to load(dataset=...)
            self.set_dataset(self.dataset)

    def _policy_args(self) -> dict[str, Any]:
        return dict(self.policy_kwargs)

    @staticmethod
    def _resolve_dataset(dataset: str | os.PathLike | GoalDataset | None, **kwargs: Any) -> GoalDataset | None:
        """A :class:`GoalDataset` subsampled by ``kwargs`` (any other option is a ``TypeError``: it is never dropped);
        a name or a path read by the installed loader (:mod:`.sources`)."""
        if dataset is None:
            return None
        if isinstance(dataset, GoalDataset):
            return subsample_loaded(dataset, kwargs, "dataset_kwargs") if kwargs else dataset
        return sources.load_dataset(dataset, **kwargs)

    def set_dataset(self, dataset: str | os.PathLike | GoalDataset, **kwargs: Any) -> None:
        """Attach the training data (checked against the model's spaces) and build the sampler on the model's device.

        :param dataset: a :class:`GoalDataset`, or a path or a name for the installed loader
        :param kwargs: arguments of ``load_dataset``. For a path or a name, none means the model's
            ``dataset_kwargs``; a :class:`GoalDataset` is taken as it is unless ``kwargs`` subsample it
            (``fraction``, ``num_episodes``, ``seed``; any other is a ``TypeError``)
        """
        if dataset is None or not isinstance(dataset, (GoalDataset, str, os.PathLike)):
            raise TypeError(
                f"dataset: expected a GoalDataset, a path or a dataset name, found {type(dataset).__name__}"
            )
        # The model's dataset_kwargs say how to read its source; a dataset already in memory was read by the caller.
        options = kwargs if kwargs or isinstance(dataset, GoalDataset) else self.dataset_kwargs
        resolved = self._resolve_dataset(dataset, **options)
        assert resolved is not None
        self._attach_dataset(resolved)

    def _attach_dataset(self, dataset: GoalDataset) -> None:
        """Check ``dataset`` against the model, warn where it is degenerate for it, and build the sampler."""
        self.check_dataset(dataset)
        for message in training_warnings(dataset, self.batch_size, getattr(self.sampling, "subgoal_steps", None)):
            warnings.warn(message, DatasetWarning, stacklevel=4)
        self.dataset = dataset
        if self.num_timesteps == 0:
            # A trained model keeps the statistics it was trained with (they are part of its input scaling).
            self.policy.set_statistics(dataset)
        seed = 0 if self.seed is None else self.seed
        self.sampler = self.sampler_class(dataset, self.sampling, self.device, seed=seed)
        self._restore_rng()

    def _restore_rng(self) -> None:
        """Resume the sampler's and torch's random streams where a loaded checkpoint left them."""
        if self.sampler is None or not self.torch_rng_state.numel():
            return
        if self.sampler_rng_state.numel():
            self.sampler.generator.set_state(self.sampler_rng_state)
        th.set_rng_state(self.torch_rng_state)
        self.sampler_rng_state, self.torch_rng_state = th.zeros(0, dtype=th.uint8), th.zeros(0, dtype=th.uint8)

    def check_dataset(self, dataset: GoalDataset) -> None:
        obs_space = self.observation_space
        expected = {
            "observations": obs_space["observation"].shape[0],
            "achieved_goals": obs_space["desired_goal"].shape[0],
            "actions": int(np.prod(self.action_space.shape)),
        }
        found = {"observations": dataset.obs_dim, "achieved_goals": dataset.goal_dim, "actions": dataset.action_dim}
        for field, dim in expected.items():
            if found[field] != dim:
                raise ValueError(
                    f"dataset field {field!r}: expected width {dim} (the model's spaces), found {found[field]}"
                )

    def get_env(self) -> VecEnv | None:
        """The env, or without one a stand-in with the model's spaces that cannot be stepped (for callbacks)."""
        if self.env is not None:
            return self.env
        if getattr(self, "_dataset_only_env", None) is None:
            obs_space, act_space = self.observation_space, self.action_space
            self._dataset_only_env = DummyVecEnv([lambda: DatasetOnlyEnv(obs_space, act_space)])
        return self._dataset_only_env

    def _excluded_save_params(self) -> list[str]:
        # averaged_policy travels as a state dict when there is one, and is rebuilt from ema_decay at load
        return [*super()._excluded_save_params(), "dataset", "sampler", "_dataset_only_env", "_loss_fn",
                "averaged_policy"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        # The random streams travel too, so that load + learn(reset_num_timesteps=False) continues bit for bit.
        averaged = [] if self.averaged_policy is None else ["averaged_policy"]
        return ["policy", "policy.optimizer", *averaged], ["sampler_rng_state", "torch_rng_state"]

    @property
    def acting_policy(self) -> Any:
        """The policy that acts (``predict``, evaluations, exports): ``averaged_policy`` with ``ema_decay``, else
        ``policy``."""
        return self.policy if self.averaged_policy is None else self.averaged_policy

    def predict(
        self,
        observation: Any,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """SB3's ``predict``, by :attr:`acting_policy` (the averaged weights when ``ema_decay`` is set)."""
        return self.acting_policy.predict(observation, state, episode_start, deterministic)

    # ---- training ---------------------------------------------------------------------------------------
    def _setup_offline_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback,
        reset_num_timesteps: bool,
        tb_log_name: str,
        progress_bar: bool,
    ) -> tuple[int, BaseCallback]:
        # SB3's _setup_learn resets an env; offline training needs none.
        self.start_time = time.time_ns()
        if self.ep_info_buffer is None or reset_num_timesteps:
            self.ep_info_buffer = deque(maxlen=self._stats_window_size)
            self.ep_success_buffer = deque(maxlen=self._stats_window_size)
        if reset_num_timesteps:
            self.num_timesteps = 0
            self._n_updates = 0
        else:
            total_timesteps += self.num_timesteps
        self._total_timesteps = total_timesteps
        self._num_timesteps_at_start = self.num_timesteps
        if not self._custom_logger:
            self._logger = utils.configure_logger(self.verbose, self.tensorboard_log, tb_log_name, reset_num_timesteps)
        if progress_bar:
            callbacks = callback if isinstance(callback, list) else ([] if callback is None else [callback])
            callback = CallbackList([*callbacks, GradientStepProgressBar()])
        callback = self._init_callback(callback, progress_bar=False)
        return total_timesteps, callback

    def learn(
        self: SelfOffline,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int | None = 1000,
        tb_log_name: str = "run",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfOffline:
        """Train for ``total_timesteps`` gradient steps.

        :param total_timesteps: gradient steps
        :param callback: SB3 callback(s); ``on_step`` runs after every gradient step
        :param log_interval: gradient steps between log dumps and non-finite checks (None: only at the end)
        :param tb_log_name: TensorBoard run name
        :param reset_num_timesteps: start the count at 0 (False continues it, with the optimiser state)
        :param progress_bar: show a progress bar of gradient steps
        """
        if self.sampler is None:
            if self.dataset_source is None:
                raise ValueError(
                    "dataset: expected a dataset to train on (pass dataset=... or call set_dataset), found None"
                )
            self.set_dataset(self.dataset_source)
        if not (isinstance(total_timesteps, (int, np.integer)) and total_timesteps >= 0):
            raise ValueError(f"total_timesteps: expected an integer >= 0, found {total_timesteps!r}")
        check_precision(self.precision, self.device)  # a loaded zip's, on this machine
        if log_interval is None:  # rl-zoo's way of turning logging off
            log_interval = sys.maxsize
        if not (isinstance(log_interval, (int, np.integer)) and log_interval >= 1):
            raise ValueError(f"log_interval: expected an integer >= 1 or None, found {log_interval!r}")
        # Named as in SB3 so that callbacks reading locals()["total_timesteps"] see the final count.
        total_timesteps, callback = self._setup_offline_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        self._maybe_compile(total_timesteps - self.num_timesteps)
        if self.averaged_policy is not None:
            averaging.restart_average(self.averaged_policy, self.policy, weights=self.num_timesteps == 0)
        callback.on_training_start(locals(), globals())
        self.policy.set_training_mode(True)
        info: dict[str, th.Tensor] = {}
        while self.num_timesteps < total_timesteps:
            self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
            self._update_learning_rate(self.policy.optimizer)
            info = self.train_step()
            self.num_timesteps += 1
            self._n_updates += 1
            if self._n_updates % log_interval == 0:
                self._log(info)
            if not callback.on_step():
                break
        if info and self._n_updates % log_interval != 0:
            self._log(info)
        callback.on_training_end()
        self.policy.set_training_mode(False)
        return self

    def _log(self, info: dict[str, th.Tensor]) -> None:
        values = {k: float(v) for k, v in info.items()}  # one host sync per log interval
        for name, value in values.items():
            if name.endswith("loss") and not math.isfinite(value):
                raise NonFiniteError(
                    f"{name} is {value} at gradient step {self.num_timesteps}; the model was not saved after this "
                    "point. Lower the learning rate, enable max_grad_norm, or check the dataset."
                )
        bad = [n for n, p in self.policy.named_parameters() if not bool(th.isfinite(p).all())]
        if bad:
            raise NonFiniteError(f"parameters {bad[:3]} became non-finite at gradient step {self.num_timesteps}")
        for name, value in values.items():
            self.logger.record(f"train/{name}", value)
        elapsed = max((time.time_ns() - self.start_time) / 1e9, 1e-9)
        self.logger.record("time/steps_per_second", int((self.num_timesteps - self._num_timesteps_at_start) / elapsed))
        self.logger.record("time/time_elapsed", int(elapsed), exclude="tensorboard")
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/learning_rate", self.lr_schedule(self._current_progress_remaining))
        self.logger.dump(step=self.num_timesteps)

    # ---- saving -----------------------------------------------------------------------------------------
    def save(  # type: ignore[override]
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: list[str] | None = None,
        include: list[str] | None = None,
    ) -> None:
        """SB3's zip plus a plain-data manifest (:mod:`sb3_nfhiql.common.checkpoints.save_util`), so that
        :meth:`load` needs no unpickling. A path is written to a temporary file in the same folder and renamed: a
        crash mid-save keeps the old one. A model with non-finite parameters is refused rather than written over a
        good one."""
        bad = [n for n, p in self.policy.named_parameters() if not bool(th.isfinite(p).all())]
        if bad:
            raise NonFiniteError(f"refusing to save: parameters {bad[:3]} are non-finite")
        if self.sampler is not None:
            self.sampler_rng_state = self.sampler.generator.get_state()
        self.torch_rng_state = th.get_rng_state()
        buffer = io.BytesIO()
        super().save(buffer, exclude, include)  # type: ignore[arg-type]
        save_util.write_checkpoint(self, buffer, path)

    @classmethod
    def load(  # type: ignore[override]
        cls,
        path: Any,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        allow_pickle: bool = False,
        **kwargs: Any,
    ):
        """Load a model zip without unpickling anything: every entry SB3 would unpickle is rebuilt from the zip's
        plain-data manifest. A zip without one (sb3-nfhiql 0.3.0 or earlier, another SB3 library) is refused unless
        ``allow_pickle=True``.

        :param path: the zip (or a file object)
        :param env: the env to attach (its spaces must match the model's)
        :param device: where to put the networks
        :param custom_objects: values that replace saved entries, as in SB3
        :param allow_pickle: load a zip without a manifest through SB3's unpickling. Unpickling runs code chosen by
            whoever wrote the file: only for files from a source you trust
        :param kwargs: attributes to set on the model (``dataset=...`` attaches training data)
        """
        label, source, manifest, written, custom_objects = save_util.open_checkpoint(
            cls, path, custom_objects, allow_pickle
        )
        source.seek(0)
        with save_util.load_errors_in_one_line(label, written):
            model = super().load(source, env=env, device=device, custom_objects=custom_objects, **kwargs)
        if manifest is None:  # unpickled: the class the zip named is only known now
            save_util.check_policy_class(cls, model, label)
        model.package_version = __version__  # its networks loaded into this version's: a re-save is this version's
        save_util.forget_machine_local(model, kwargs)
        model._restore_rng()  # when the dataset came in through kwargs, the sampler exists already
        return model
