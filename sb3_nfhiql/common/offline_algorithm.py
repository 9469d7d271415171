"""What every offline goal-conditioned algorithm of the package shares: spaces from the dataset, a training loop
that counts gradient steps, logging, non-finite checks and atomic saves."""

from __future__ import annotations

import io
import json
import math
import os
import pathlib
import sys
import tempfile
import time
import warnings
import zipfile
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, Optional, TypeVar, Union

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common import utils
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ProgressBarCallback
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from sb3_nfhiql.common import allocator
from sb3_nfhiql.common.buffers import GoalRelabelSampler, GoalSampling
from sb3_nfhiql.common.dataset import GoalDataset
from sb3_nfhiql.common.networks import polyak_update
from sb3_nfhiql.version import __version__

SelfOffline = TypeVar("SelfOffline", bound="OfflineGoalAlgorithm")

# A learn() call this long compiles the losses by default, where compiling pays: compilation costs ~40 s on a
# 2-core CPU. On the CPU it pays only for small layers, where per-operator overhead dominates (NF-HIQL at the
# CPU sizes, 256 x 256 activations: 9% faster); at OGBench's sizes (1024 x 512) inductor's fused kernels run
# slower than eager PyTorch's (14-28% slower steps, benchmarks/RESULTS.md).
COMPILE_MIN_STEPS = 20_000
# batch_size x the widest layer, in elements, up to which the CPU compiles by default.
COMPILE_MAX_CPU_ACTIVATION = 2**17

# torch.set_float32_matmul_precision's levels. "medium" lets float32 matmuls run in bfloat16 inside (AMX or
# AVX512-BF16 CPUs, CUDA), "high" in TF32 (CUDA): weights and activations stay float32, as with TF32 on a GPU.
MATMUL_PRECISIONS = ("highest", "high", "medium")


def _written_by(path: Any) -> str:
    """The sb3-nfhiql version recorded in a model zip ("0.1.0 or earlier" when none is)."""
    try:
        with zipfile.ZipFile(path) as zf:
            version = json.loads(zf.read("data")).get("package_version")
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        version = None
    return f"sb3-nfhiql {version}" if isinstance(version, str) else "sb3-nfhiql 0.1.0 or earlier"


class NonFiniteError(FloatingPointError):
    """A loss or a parameter became NaN or inf during training."""


class CheckpointError(ValueError):
    """A saved model that cannot be read (truncated, corrupted or not a model zip)."""


class GradientStepProgressBar(ProgressBarCallback):
    """SB3's progress bar, counting one gradient step per call (its own counts ``n_envs`` env steps)."""

    def _on_step(self) -> bool:
        self.pbar.update(1)
        return True


def check_matmul_precision(matmul_precision: Optional[str]) -> None:
    if matmul_precision is not None and matmul_precision not in MATMUL_PRECISIONS:
        raise ValueError(f"matmul_precision: expected None or one of {MATMUL_PRECISIONS}, found {matmul_precision!r}")


@contextmanager
def float32_matmul_precision(precision: Optional[str]) -> Iterator[None]:
    """Run a block with torch's float32 matmul precision set to ``precision`` (None: leave it), then restore it,
    so that a model's setting never leaks into the user's other torch code."""
    if precision is None:
        yield
        return
    previous = th.get_float32_matmul_precision()
    th.set_float32_matmul_precision(precision)
    try:
        yield
    finally:
        th.set_float32_matmul_precision(previous)


def check_open_unit(**values: float) -> None:
    """A ValueError naming the first argument outside (0, 1)."""
    for name, value in values.items():
        if not 0.0 < value < 1.0:
            raise ValueError(f"{name}: expected a value in (0, 1), found {value!r}")


def check_non_negative(**values: float) -> None:
    """A ValueError naming the first argument below 0 (or NaN)."""
    for name, value in values.items():
        if not value >= 0.0:
            raise ValueError(f"{name}: expected a value >= 0, found {value!r}")


class DatasetOnlyEnv(gym.Env):
    """Stands in for the missing simulator: it has the model's spaces and refuses to be stepped.

    SB3's callbacks (EvalCallback, StopTrainingOnMaxEpisodes, ...) read ``model.get_env()`` for its type and
    ``num_envs``; an offline model trained from a dataset alone hands them this, wrapped in a DummyVecEnv.
    """

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space) -> None:
        self.observation_space, self.action_space = observation_space, action_space

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None) -> Any:
        raise RuntimeError("this model trains from a dataset and has no environment: pass env=... or use set_env()")

    def step(self, action: Any) -> Any:
        return self.reset()


def resolve_dataset(dataset: Union[str, os.PathLike, GoalDataset, None], **kwargs: Any) -> Optional[GoalDataset]:
    if dataset is None or isinstance(dataset, GoalDataset):
        return dataset
    from sb3_nfhiql.common.loaders import load_dataset

    return load_dataset(dataset, **kwargs)


class OfflineGoalAlgorithm(BaseAlgorithm):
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
    :param keep_freed_memory: on Linux/glibc and the CPU, keep freed memory in the process for reuse from the first
        gradient step on (:func:`sb3_nfhiql.common.allocator.keep_freed_memory`, process-wide): the large
        temporaries of a step then stop page-faulting, 7-15% faster at the default sizes; the process keeps its
        peak heap
    :param dataset_kwargs: arguments of ``load_dataset`` when ``dataset`` is a path or a name
    :param tensorboard_log: TensorBoard folder
    :param verbose: 0 silent, 1 info
    :param device: ``"auto"``, ``"cpu"``, ``"cuda"``
    :param seed: seed of torch, numpy and the sampler
    """

    def __init__(
        self,
        policy: Union[str, type],
        env: Optional[Union[GymEnv, str]],
        dataset: Union[str, os.PathLike, GoalDataset, None],
        learning_rate: Union[float, Schedule],
        batch_size: int,
        sampling: GoalSampling,
        policy_kwargs: Optional[dict[str, Any]] = None,
        max_grad_norm: Optional[float] = None,
        compile_losses: Optional[bool] = None,
        matmul_precision: Optional[str] = None,
        keep_freed_memory: bool = True,
        dataset_kwargs: Optional[dict[str, Any]] = None,
        tensorboard_log: Optional[str] = None,
        verbose: int = 0,
        device: Union[th.device, str] = "auto",
        seed: Optional[int] = None,
    ) -> None:
        check_matmul_precision(matmul_precision)
        if not (isinstance(batch_size, (int, np.integer)) and batch_size >= 1):
            raise ValueError(f"batch_size: expected an integer >= 1, found {batch_size!r}")
        if max_grad_norm is not None and not max_grad_norm > 0:
            raise ValueError(f"max_grad_norm: expected None or a value > 0, found {max_grad_norm!r}")
        if isinstance(env, str):
            from sb3_nfhiql.envs import make_goal_env

            env = make_goal_env(env)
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
        self.batch_size = int(batch_size)
        self.sampling = sampling
        self.max_grad_norm = max_grad_norm
        self.compile_losses = compile_losses
        self.matmul_precision = matmul_precision
        self.keep_freed_memory = bool(keep_freed_memory)
        self.package_version = __version__  # saved with the model: which networks a zip holds
        # Random streams saved with a checkpoint (empty: nothing to restore).
        self.sampler_rng_state = th.zeros(0, dtype=th.uint8)
        self.torch_rng_state = th.zeros(0, dtype=th.uint8)
        self._loss_fn: Optional[Any] = None
        self.dataset_kwargs = dict(dataset_kwargs or {})
        # Kept so that a loaded model can reload the same data by name; the data itself is never pickled.
        self.dataset_source = None if dataset is None or isinstance(dataset, GoalDataset) else os.fspath(dataset)
        self.dataset = resolve_dataset(dataset, **self.dataset_kwargs)
        self.sampler: Optional[GoalRelabelSampler] = None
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
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        self.policy = self.policy_class(self.observation_space, self.action_space, self.lr_schedule, **self._policy_args())
        self.policy = self.policy.to(self.device)
        if self.dataset is not None:
            self.set_dataset(self.dataset)

    def _policy_args(self) -> dict[str, Any]:
        return dict(self.policy_kwargs)

    def set_dataset(self, dataset: Union[str, os.PathLike, GoalDataset], **kwargs: Any) -> None:
        """Attach the training data (checked against the model's spaces) and build the sampler on the model's device."""
        dataset = resolve_dataset(dataset, **(kwargs or self.dataset_kwargs))
        assert dataset is not None
        self.check_dataset(dataset)
        self.dataset = dataset
        if self.num_timesteps == 0:
            # A trained model keeps the statistics it was trained with (they are part of its input scaling).
            self.policy.set_statistics(dataset)
        self.sampler = GoalRelabelSampler(dataset, self.sampling, self.device, seed=0 if self.seed is None else self.seed)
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

    def get_env(self) -> Optional[VecEnv]:
        """The env, or without one a stand-in with the model's spaces that cannot be stepped (for callbacks)."""
        if self.env is not None:
            return self.env
        if getattr(self, "_dataset_only_env", None) is None:
            obs_space, act_space = self.observation_space, self.action_space
            self._dataset_only_env = DummyVecEnv([lambda: DatasetOnlyEnv(obs_space, act_space)])
        return self._dataset_only_env

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "dataset", "sampler", "_dataset_only_env", "_loss_fn"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        # The random streams travel too, so that load + learn(reset_num_timesteps=False) continues bit for bit.
        return ["policy", "policy.optimizer"], ["sampler_rng_state", "torch_rng_state"]

    # ---- training ---------------------------------------------------------------------------------------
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
        loss_fn = self._loss_fn or self.compute_losses
        try:
            loss, info = loss_fn(self.sampler.sample(self.batch_size))
        except Exception as e:  # noqa: BLE001 - a compiler failure must not end a run
            if loss_fn is self.compute_losses:
                raise
            warnings.warn(f"torch.compile of the losses failed ({type(e).__name__}: {e}); continuing in eager mode")
            self._loss_fn = None
            return self._train_step()
        self._clip_and_step(loss)
        for online, target in self.target_networks():
            polyak_update(list(online.parameters()), list(target.parameters()), self.tau)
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

    def _setup_offline_learn(
        self, total_timesteps: int, callback: MaybeCallback, reset_num_timesteps: bool, tb_log_name: str, progress_bar: bool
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
        log_interval: Optional[int] = 1000,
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
                raise ValueError("dataset: expected a dataset to train on (pass dataset=... or call set_dataset), found None")
            self.set_dataset(self.dataset_source)
        if not (isinstance(total_timesteps, (int, np.integer)) and total_timesteps >= 0):
            raise ValueError(f"total_timesteps: expected an integer >= 0, found {total_timesteps!r}")
        if log_interval is None:  # rl-zoo's way of turning logging off
            log_interval = sys.maxsize
        if not (isinstance(log_interval, (int, np.integer)) and log_interval >= 1):
            raise ValueError(f"log_interval: expected an integer >= 1 or None, found {log_interval!r}")
        # Named as in SB3 so that callbacks reading locals()["total_timesteps"] see the final count.
        total_timesteps, callback = self._setup_offline_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        self._maybe_compile(total_timesteps - self.num_timesteps)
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

    def _clip_and_step(self, loss: th.Tensor) -> None:
        opt = self.policy.optimizer
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if self.max_grad_norm is not None:
            th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
        opt.step()

    # ---- saving -----------------------------------------------------------------------------------------
    def save(self, path: Union[str, pathlib.Path, io.BufferedIOBase], exclude: Optional[list[str]] = None, include: Optional[list[str]] = None) -> None:  # type: ignore[override]
        """SB3's zip, written to a temporary file in the same folder and renamed: a crash mid-save keeps the old one.
        A model with non-finite parameters is refused rather than written over a good one."""
        bad = [n for n, p in self.policy.named_parameters() if not bool(th.isfinite(p).all())]
        if bad:
            raise NonFiniteError(f"refusing to save: parameters {bad[:3]} are non-finite")
        if self.sampler is not None:
            self.sampler_rng_state = self.sampler.generator.get_state()
        self.torch_rng_state = th.get_rng_state()
        if not isinstance(path, (str, os.PathLike)):
            return super().save(path, exclude, include)
        path = pathlib.Path(path)
        if path.suffix != ".zip":
            path = path.with_suffix(".zip")
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".zip.tmp", dir=path.parent)
        os.close(fd)
        try:
            with open(tmp, "wb") as f:
                super().save(f, exclude, include)  # type: ignore[arg-type]
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)

    @classmethod
    def load(cls, path: Any, env: Optional[GymEnv] = None, device: Union[th.device, str] = "auto", **kwargs: Any):  # type: ignore[override]
        """SB3's load, with a clear error for a file that is not a readable model zip."""
        if isinstance(path, (str, os.PathLike)):
            p = pathlib.Path(path)
            if not p.exists() and p.with_suffix(".zip").exists():
                p = p.with_suffix(".zip")
            if not p.exists():
                raise FileNotFoundError(f"path: expected an existing model zip, found no file at {os.fspath(path)!r}")
            try:
                with zipfile.ZipFile(p) as zf:
                    broken = zf.testzip()
                    names = set(zf.namelist())
            except zipfile.BadZipFile as e:
                raise CheckpointError(f"path {str(p)!r}: expected an SB3 model zip, found a truncated or corrupted file ({e})") from e
            if broken is not None or not {"data", "policy.pth"} <= names:
                raise CheckpointError(
                    f"path {str(p)!r}: expected an SB3 model zip with 'data' and 'policy.pth', found "
                    f"{'a corrupted member ' + repr(broken) if broken else sorted(names)}"
                )
            path = p
        try:
            model = super().load(path, env=env, device=device, **kwargs)
        except RuntimeError as e:
            if "state_dict" not in str(e):
                raise
            written_by = _written_by(path)
            raise CheckpointError(
                f"path {str(path)!r}: expected the networks of sb3-nfhiql {__version__}, found a zip written by "
                f"{written_by} whose parameters do not match ({str(e).splitlines()[0]}). The layer order and "
                "initialisation changed in 0.2.0 (CHANGELOG.md): retrain, or load it with the version that wrote it."
            ) from e
        model.package_version = __version__  # its networks loaded into this version's: a re-save is this version's
        model._restore_rng()  # when the dataset came in through kwargs, the sampler exists already
        return model
