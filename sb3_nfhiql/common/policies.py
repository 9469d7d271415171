"""What every goal-conditioned policy of the package shares (Dict goal spaces, dataset statistics as buffers,
input scaling, batching of ``predict`` inputs, head construction, the optimiser) and the flat actor policy that
the flat algorithms (GCBC, GCIQL, GCIVL, NF-GCIQL) build on."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.common.utils import ConstantSchedule

from sb3_nfhiql.common.data.dataset import GoalDataset
from sb3_nfhiql.common.export.hierarchy import as_goal_batch, episode_starts
from sb3_nfhiql.common.export.runtime import FORMAT_VERSION, NumpyPolicy
from sb3_nfhiql.common.nn.flows import ConditionalRealNVP
from sb3_nfhiql.common.nn.heads import ConditionalHead, DiagGaussianHead
from sb3_nfhiql.common.nn.networks import as_array, describes

#: What a NumPy spec holds: the JSON-able spec and its named arrays.
NumpySpec = tuple[dict[str, Any], dict[str, np.ndarray]]

ACTOR_HEADS = ("flow", "gaussian")

# The NumPy pass serves products up to this many multiply-adds per layer (one row through 512x512). OpenBLAS
# splits larger ones over threads, whose hand-offs cost milliseconds when the cores are busy (measured: a
# (64, 256) @ (256, 256) product took 16 ms with the CPU oversubscribed, against 0.3 ms for PyTorch's call).
NUMPY_PREDICT_MAX_WORK = 512 * 512


def goal_space_dims(observation_space: spaces.Space) -> tuple[int, int]:
    """``(obs_dim, goal_dim)`` of a goal-env Dict space; a clear error for anything else."""
    if not isinstance(observation_space, spaces.Dict) or not (
        {"observation", "desired_goal"} <= set(observation_space.spaces)
    ):
        raise ValueError(
            "observation_space: expected a Dict with 'observation' and 'desired_goal' (wrap flat envs with "
            f"sb3_nfhiql.make_goal_env), found {observation_space}"
        )
    obs, goal = observation_space["observation"], observation_space["desired_goal"]
    for key, space in (("observation", obs), ("desired_goal", goal)):
        if not isinstance(space, spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"observation_space[{key!r}]: expected a 1-D Box, found {space}")
    return obs.shape[0], goal.shape[0]


def make_head(kind: str, dim: int, context_dim: int, kwargs: dict[str, Any]) -> ConditionalHead:
    """A conditional density head: ``"flow"`` (RealNVP) or ``"gaussian"``."""
    if kind == "flow":
        return ConditionalRealNVP(dim, context_dim, **kwargs)
    if kind == "gaussian":
        return DiagGaussianHead(dim, context_dim, **kwargs)
    raise ValueError(f"actor_head: expected one of {ACTOR_HEADS}, found {kind!r}")


def mean_std(x: np.ndarray) -> tuple[th.Tensor, th.Tensor]:
    """Per-feature mean and standard deviation (floored at 1e-6), accumulated in float64."""
    x64 = x.astype(np.float64)
    return th.as_tensor(x64.mean(0)), th.as_tensor(np.maximum(x64.std(0), 1e-6))


class GoalConditionedPolicy(BasePolicy):
    """Base of the package's policies. Subclasses build their modules in :meth:`_build_networks`; a module whose
    name starts with ``target_`` stays out of the optimiser.

    :param observation_space: Dict with ``observation`` and ``desired_goal`` (and optionally ``achieved_goal``)
    :param action_space: Box action space
    :param lr_schedule: learning-rate schedule of the single optimiser
    :param temperature: temperature of stochastic (``deterministic=False``) prediction
    :param normalize_observations: standardise observations and goals with the dataset's statistics
    :param optimizer_class: the optimiser (Adam by default, fused where the device supports it)
    :param optimizer_kwargs: its arguments
    """

    #: ``predict(..., deterministic=True)`` on the CPU runs the NumPy runtime (:mod:`sb3_nfhiql.common.export.runtime`)
    #: on views of the weights: for one observation, per-operator overhead is most of PyTorch's time
    #: (benchmarks/studies/speed/history.md). Set False on an instance to predict with PyTorch.
    numpy_predict: bool = True

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        temperature: float = 1.0,
        normalize_observations: bool = False,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            normalize_images=False,
        )
        if not isinstance(action_space, spaces.Box):
            raise ValueError(f"action_space: expected a Box, found {action_space}")
        if not temperature >= 0.0:
            raise ValueError(f"temperature: expected a value >= 0, found {temperature!r}")
        self.obs_dim, self.goal_dim = goal_space_dims(observation_space)
        self.action_dim = int(np.prod(action_space.shape))
        self.temperature = temperature
        self.normalize_observations = normalize_observations
        self._build_networks()
        # Statistics travel with the weights (SB3 saves buffers in the state dict): prediction needs no dataset.
        for name, dim in (("obs", self.obs_dim), ("goal", self.goal_dim)):
            self.register_buffer(f"{name}_mean", th.zeros(dim))
            self.register_buffer(f"{name}_std", th.ones(dim))
        self.register_buffer("action_low", th.as_tensor(action_space.low, dtype=th.float32).reshape(-1))
        self.register_buffer("action_high", th.as_tensor(action_space.high, dtype=th.float32).reshape(-1))
        params = [p for name, p in self.named_parameters() if not name.startswith("target_")]
        kwargs = dict(self.optimizer_kwargs)
        if self.optimizer_class in (th.optim.Adam, th.optim.AdamW):
            # One fused kernel instead of a dozen per parameter (measured in benchmarks/studies/speed/history.md).
            kwargs.setdefault("fused", True)
        self.optimizer = self.optimizer_class(params, lr=lr_schedule(1), **kwargs)

    def _build_networks(self) -> None:
        raise NotImplementedError

    # ---- statistics and input scaling -------------------------------------------------------------------
    @th.no_grad()
    def set_statistics(self, dataset: GoalDataset) -> None:
        """Store the dataset's means and standard deviations as buffers (used with ``normalize_observations``)."""
        if dataset.obs_dim != self.obs_dim or dataset.goal_dim != self.goal_dim:
            raise ValueError(
                f"dataset: expected obs_dim={self.obs_dim} and goal_dim={self.goal_dim} (the model's), "
                f"found obs_dim={dataset.obs_dim} and goal_dim={dataset.goal_dim}"
            )
        if self.normalize_observations:
            for name, x in (("obs", dataset.observations), ("goal", dataset.achieved_goals)):
                mean, std = mean_std(x)
                getattr(self, f"{name}_mean").copy_(mean)
                getattr(self, f"{name}_std").copy_(std)

    def scale_obs(self, obs: th.Tensor) -> th.Tensor:
        return (obs - self.obs_mean) / self.obs_std

    def scale_goal(self, goal: th.Tensor) -> th.Tensor:
        return (goal - self.goal_mean) / self.goal_std

    def clip_actions(self, actions: th.Tensor) -> th.Tensor:
        return th.maximum(th.minimum(actions, self.action_high), self.action_low)

    # ---- prediction helpers -----------------------------------------------------------------------------
    @staticmethod
    def _rows(observation: Any) -> int:
        """How many envs a ``predict`` call serves (1 for anything malformed: the full check comes later)."""
        try:
            shape = np.shape(observation["observation"])
        except (KeyError, TypeError, IndexError):
            return 1
        return shape[0] if len(shape) == 2 else 1

    def _as_batch(self, observation: dict[str, np.ndarray] | Any) -> tuple[np.ndarray, np.ndarray, bool]:
        """``(obs [n, obs_dim], goal [n, goal_dim], unbatched)`` as float32, or a ValueError naming the key."""
        return as_goal_batch(observation, self.obs_dim, self.goal_dim)

    def _sample(self, head: ConditionalHead, context: th.Tensor, deterministic: bool) -> th.Tensor:
        if deterministic:
            return head.deterministic(context)
        return head.predict_sample(context, temperature=self.temperature)

    # ---- the NumPy spec: the deterministic policy as data, for the NumPy runtime ----------------------------
    def numpy_spec(self, copy: bool = True, *, missing: list[str] | None = None) -> NumpySpec | None:
        """The deterministic policy as a JSON-able spec and its arrays (the format of
        :mod:`sb3_nfhiql.common.export.runtime`), or None where a part has no NumPy pass (PyTorch then predicts).

        This class exports what every policy shares (input scaling, action bounds, dims) and the actors through
        :meth:`_numpy_actors`; a subclass may override either to export its own.

        :param copy: copy the weights (an export), or view them (CPU only: the arrays follow in-place updates)
        :param missing: where given, the parts without a NumPy pass are appended to it (for error messages)
        """
        missing = [] if missing is None else missing
        if not describes(self, GoalConditionedPolicy, "scale_obs", "scale_goal", "clip_actions", "_sample"):
            # the spec states this class's scaling, clip and head call: a subclass changed one of them
            missing.append(f"{type(self).__name__} overrides scale_obs, scale_goal, clip_actions or _sample")
            return None
        arrays = {
            name: as_array(getattr(self, name), copy)
            for name in ("obs_mean", "obs_std", "goal_mean", "goal_std", "action_low", "action_high")
        }
        actors = self._numpy_actors(arrays, copy, missing)
        if actors is None:
            return None
        spec = dict(actors, version=FORMAT_VERSION, obs_dim=self.obs_dim, goal_dim=self.goal_dim,
                    action_dim=self.action_dim)
        return spec, arrays

    def _numpy_actors(self, arrays: dict[str, np.ndarray], copy: bool, missing: list[str]) -> dict[str, Any] | None:
        """The spec entries of the actors (``kind``, contexts, heads), their arrays written into ``arrays``; None
        here: a policy that does not describe its actors predicts with PyTorch.

        :param arrays: where the arrays are written
        :param copy: copy the weights, or view them
        :param missing: where the parts without a NumPy pass are appended
        """
        missing.append(f"{type(self).__name__} does not export its actors")
        return None

    def _export_head(
        self, name: str, prefix: str, arrays: dict[str, np.ndarray], copy: bool, missing: list[str]
    ) -> dict[str, Any] | None:
        """The spec of the head ``self.<name>``, or None, noted in ``missing``.

        :param name: attribute of the head
        :param prefix: prefix of its array names
        :param arrays: where the arrays are written
        :param copy: copy the weights, or view them
        :param missing: where a head without a NumPy pass is noted
        """
        head = getattr(self, name)
        spec = head.export(prefix, arrays, copy)
        if spec is None:
            strategy = getattr(head, "deterministic_strategy", None)
            missing.append(f"{name} ({type(head).__name__}, deterministic_strategy={strategy!r})")
        return spec

    def numpy_sources(self) -> list[th.Tensor]:
        """The tensors that the derived arrays of ``numpy_spec(copy=False)`` (LU matrices) are computed from: an
        engine on views of the weights is rebuilt when one of them changes in place."""
        return [t for m in self.modules() if getattr(m, "export_derives_arrays", False) for t in m.parameters()]

    # ---- the NumPy forward pass of deterministic CPU predict ---------------------------------------------
    def _numpy_policy(self, deterministic: bool, rows: int = 1) -> NumpyPolicy | None:
        """The cached NumPy policy on views of the weights, or None where PyTorch must predict (stochastic
        actions, another device, a head or layer the NumPy pass does not have, batches too large for it)."""
        if not (deterministic and self.numpy_predict):
            return None
        # Cached per device: moving the policy drops it (_apply), so the device is checked once, at build (SB3's
        # self.device walks the parameters: ~40 us, an eighth of the action).
        engine = self.__dict__.get("_numpy_engine")
        if engine is None or (engine and engine.stale()):
            engine = self._build_numpy_policy()
            self.__dict__["_numpy_engine"] = engine
        if not engine or rows * engine.rows_per_observation * engine.largest_layer > NUMPY_PREDICT_MAX_WORK:
            return None
        return engine

    def _build_numpy_policy(self) -> NumpyPolicy | bool:
        if self.device.type != "cpu":
            return False
        exported = self.numpy_spec(copy=False)
        if exported is None:
            return False
        try:
            return NumpyPolicy.from_spec(*exported, sources=self.numpy_sources())
        except ValueError:  # a subclass's own spec that this runtime cannot run
            return False

    def _drop_numpy_policy(self) -> None:
        # Views follow in-place updates, and derived arrays (LU products) are rebuilt when their tensors'
        # versions change; replaced tensors are not seen: rebuilt on the next call after anything that
        # may replace or move them (training mode, loading, moving, casting).
        self.__dict__["_numpy_engine"] = None

    def train(self, mode: bool = True) -> GoalConditionedPolicy:
        self._drop_numpy_policy()
        return super().train(mode)

    def _apply(self, fn: Any, *args: Any, **kwargs: Any) -> GoalConditionedPolicy:
        self._drop_numpy_policy()
        return super()._apply(fn, *args, **kwargs)

    def load_state_dict(self, state_dict: Any, *args: Any, **kwargs: Any) -> Any:
        self._drop_numpy_policy()
        return super().load_state_dict(state_dict, *args, **kwargs)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_numpy_engine"] = None  # views into this process's tensors
        return state

    def flow_heads(self) -> list[ConditionalHead]:
        """The actor heads (flows or Gaussians)."""
        raise NotImplementedError

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        # BasePolicy.load rebuilds from these: our constructors take an lr schedule and no normalize_images.
        data.pop("normalize_images", None)
        data.update(
            lr_schedule=ConstantSchedule(float(self.optimizer.param_groups[0]["lr"])),
            temperature=self.temperature,
            normalize_observations=self.normalize_observations,
            optimizer_class=self.optimizer_class,
            optimizer_kwargs=self.optimizer_kwargs,
        )
        return data


class FlatGoalPolicy(GoalConditionedPolicy):
    """A flat goal-conditioned actor ``pi(a | s, g)`` on the context ``[s; g]`` (Gaussian by default).

    :param observation_space: Dict with ``observation`` and ``desired_goal`` (and optionally ``achieved_goal``)
    :param action_space: Box action space
    :param lr_schedule: learning-rate schedule of the single Adam optimiser
    :param actor_head: ``"gaussian"`` (3x512 MLP, fixed std 1) or ``"flow"`` (conditional RealNVP)
    :param actor_kwargs: constructor arguments of the head
    :param temperature: temperature of stochastic (``deterministic=False``) prediction
    :param normalize_observations: standardise observations and goals with the dataset's statistics
    :param optimizer_class: the optimiser
    :param optimizer_kwargs: its arguments
    """

    #: Head arguments a subclass stands for, laid under ``actor_kwargs`` key by key (NF-GCBC's flow settings).
    default_actor_kwargs: ClassVar[dict[str, Any]] = {}

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        actor_head: str = "gaussian",
        actor_kwargs: dict[str, Any] | None = None,
        temperature: float = 1.0,
        normalize_observations: bool = False,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ) -> None:
        if actor_head not in ACTOR_HEADS:
            raise ValueError(f"actor_head: expected one of {ACTOR_HEADS}, found {actor_head!r}")
        if actor_kwargs is not None and not isinstance(actor_kwargs, dict):
            raise ValueError(f"actor_kwargs: expected a dict, found {actor_kwargs!r}")
        self.actor_head = actor_head
        self.actor_kwargs = {**self.default_actor_kwargs, **(actor_kwargs or {})}
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            temperature=temperature,
            normalize_observations=normalize_observations,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
        )

    def _build_networks(self) -> None:
        """The trainable modules; subclasses (GCIQL's critic) add theirs (a module named ``target_*`` stays out of the
        optimiser)."""
        self.actor = make_head(self.actor_head, self.action_dim, self.obs_dim + self.goal_dim, self.actor_kwargs)

    def actor_context(self, obs: th.Tensor, goal: th.Tensor) -> th.Tensor:
        """The actor's context ``[s; g]`` from scaled observations and goals."""
        return th.cat([obs, goal], dim=-1)

    def flow_heads(self) -> list[ConditionalHead]:
        return [self.actor]

    def _numpy_actors(self, arrays: dict[str, np.ndarray], copy: bool, missing: list[str]) -> dict[str, Any] | None:
        """The actor on the context ``[s; g]`` of scaled inputs, then the clip (see :meth:`numpy_spec`)."""
        if not describes(self, FlatGoalPolicy, "actor_context", "act"):
            # the spec states FlatGoalPolicy's context and act: a subclass that changed them would get a stale pass
            missing.append(f"{type(self).__name__} overrides actor_context or act")
            return None
        actor = self._export_head("actor", "actor", arrays, copy, missing)
        if actor is None:
            return None
        return {"kind": "flat", "actor_context": ["obs", "goal"], "actor": actor}

    # ---- prediction -------------------------------------------------------------------------------------
    @th.no_grad()
    def act(self, obs: th.Tensor, goal: th.Tensor, deterministic: bool) -> th.Tensor:
        """``a ~ pi(. | s, g)`` from raw observations and goals, clipped to the action bounds."""
        context = self.actor_context(self.scale_obs(obs), self.scale_goal(goal))
        return self.clip_actions(self._sample(self.actor, context, deterministic))

    def predict(  # type: ignore[override]
        self,
        observation: dict[str, np.ndarray],
        state: Any | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, Any | None]:
        """Flat action for each env; the policy is stateless, so ``state`` comes back unchanged.

        :param observation: Dict with ``observation`` and ``desired_goal`` (finite values), unbatched or
            ``(n_envs, dim)``
        :param state: returned as it is
        :param episode_start: ``[n_envs]`` bools, one per env (unused, but checked as in hierarchical policies)
        :param deterministic: the head's deterministic strategy, else a sample at the policy's temperature
        :return: actions (float32, within the action bounds) and ``state``
        """
        if self.training:  # walking the module tree costs more than the actors themselves at batch 1
            self.set_training_mode(False)
        engine = self._numpy_policy(deterministic, self._rows(observation))
        if engine is not None:
            return engine.predict(observation, None, episode_start)[0], state
        obs_np, goal_np, unbatched = self._as_batch(observation)
        episode_starts(episode_start, len(obs_np))
        obs = th.as_tensor(obs_np, device=self.device)
        goal = th.as_tensor(goal_np, device=self.device)
        actions = self.act(obs, goal, deterministic).cpu().numpy()
        actions = actions.reshape((len(obs_np), *self.action_space.shape))
        return (actions[0] if unbatched else actions), state

    def _predict(self, observation: Any, deterministic: bool = False) -> th.Tensor:
        return self.act(observation["observation"], observation["desired_goal"], deterministic)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(actor_head=self.actor_head, actor_kwargs=self.actor_kwargs)
        return data
