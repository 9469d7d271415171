"""Small synthetic data shared by the tests: a 2-D point moving in the unit square, no simulator needed; and the
helpers of the algorithm contract (tests/test_contract.py): small model sizes derived from the policy's
constructor, trained-looking weights, and a runner for scripts in a Python that cannot import torch.

Test modules import these with ``from conftest import ...`` (pytest puts tests/ on ``sys.path``), never from
one another."""

from __future__ import annotations

import inspect
import os
import subprocess
import sys
import textwrap
from typing import Any

import numpy as np
import pytest
import torch as th

from sb3_nfhiql import GoalDataset

th.set_num_threads(1)


def point_dataset(num_episodes: int = 20, length: int = 101, seed: int = 0, noise: float = 0.3) -> GoalDataset:
    """Episodes of a point that walks toward a random waypoint with noisy unit actions: ``s' = s + 0.05 a``."""
    rng = np.random.default_rng(seed)
    obs, acts = [], []
    for _ in range(num_episodes):
        s = rng.uniform(0, 1, 2)
        target = rng.uniform(0, 1, 2)
        for _ in range(length):
            if np.linalg.norm(target - s) < 0.05:
                target = rng.uniform(0, 1, 2)
            direction = (target - s) / (np.linalg.norm(target - s) + 1e-8)
            a = np.clip(direction + noise * rng.standard_normal(2), -1, 1)
            obs.append(s.copy())
            acts.append(a)
            s = np.clip(s + 0.05 * a, 0, 1)
    terminals = np.zeros(num_episodes * length, bool)
    terminals[length - 1 :: length] = True
    observations = np.asarray(obs, np.float32)
    return GoalDataset(observations, np.asarray(acts, np.float32), observations, terminals, name="point")


@pytest.fixture(scope="session")
def small_point_dataset() -> GoalDataset:
    return point_dataset()


class PointGoalEnv:
    """The point of :func:`point_dataset` as a goal env (Dict observation, success within 0.05 of the goal)."""

    def __new__(cls, *args, **kwargs):  # build lazily so conftest imports stay cheap
        import gymnasium as gym
        from gymnasium import spaces

        class _PointGoalEnv(gym.Env):
            metadata: dict = {"render_modes": []}

            def __init__(self, max_steps: int = 60) -> None:
                box = spaces.Box(-np.inf, np.inf, (2,), np.float32)
                self.observation_space = spaces.Dict({"observation": box, "achieved_goal": box, "desired_goal": box})
                self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
                self.max_steps = max_steps

            def _obs(self) -> dict:
                s = self.s.astype(np.float32)
                return {"observation": s, "achieved_goal": s.copy(), "desired_goal": self.goal.astype(np.float32)}

            def reset(self, *, seed=None, options=None):
                super().reset(seed=seed)
                self.s = self.np_random.uniform(0, 1, 2)
                self.goal = self.np_random.uniform(0, 1, 2)
                self.t = 0
                return self._obs(), {}

            def step(self, action):
                self.s = np.clip(self.s + 0.05 * np.clip(action, -1, 1), 0, 1)
                self.t += 1
                success = bool(np.linalg.norm(self.s - self.goal) < 0.05)
                info = {"is_success": success}
                return self._obs(), float(success) - 1.0, success, self.t >= self.max_steps, info

        return _PointGoalEnv(*args, **kwargs)


def goal_obs(dataset: GoalDataset, rows: Any, goal_rows: Any) -> dict[str, np.ndarray]:
    """A batched goal-env observation: the states of ``rows``, the goals those of ``goal_rows``."""
    return {
        "observation": dataset.observations[rows],
        "achieved_goal": dataset.observations[rows],
        "desired_goal": dataset.observations[goal_rows],
    }


def widened(dataset: GoalDataset, field: str) -> GoalDataset:
    """``dataset`` with one column more in ``field`` (``"observations"``, ``"achieved_goals"`` or ``"actions"``)."""
    arrays = dict(observations=dataset.observations, actions=dataset.actions, achieved_goals=dataset.achieved_goals)
    arrays[field] = np.concatenate([arrays[field], arrays[field][:, :1]], axis=1)
    return GoalDataset(arrays["observations"], arrays["actions"], arrays["achieved_goals"], dataset.terminals)


def wide_goal_env():
    """:class:`PointGoalEnv` with 3-wide observations and goals: spaces no 2-D point model accepts."""
    from gymnasium import spaces

    env = PointGoalEnv()
    box = spaces.Box(-np.inf, np.inf, (3,), np.float32)
    env.observation_space = spaces.Dict({"observation": box, "achieved_goal": box, "desired_goal": box})
    return env


# ---- the algorithm contract's generic model builder ---------------------------------------------------------
#: The values of an ``actor_head`` policy argument.
ACTOR_HEADS = ("flow", "gaussian")
SMALL_HIDDEN = (32, 32)
SMALL_COUPLINGS = 2


def policy_class(algo: type) -> type:
    """The policy class an algorithm builds by default (SB3's ``"MultiInputPolicy"`` alias)."""
    return algo.policy_aliases["MultiInputPolicy"]


def policy_parameters(algo: type) -> dict[str, inspect.Parameter]:
    """The named constructor parameters of ``algo``'s policy over its MRO (subclasses take ``**kwargs`` and pass
    them on) down to the first ``__init__`` without ``**kwargs`` (its signature is complete: NF-GCBC's policy takes
    no ``actor_head``); where several ``__init__`` name one, the most derived wins (its default is the one in
    effect). SB3's and torch's own bases are left out: the package's policies do not pass their arguments on."""
    params: dict[str, inspect.Parameter] = {}
    for klass in policy_class(algo).__mro__:
        if klass.__module__.split(".")[0] in ("stable_baselines3", "torch", "builtins"):
            continue
        init = klass.__dict__.get("__init__")
        if init is None or not inspect.isfunction(init):
            continue
        signature = inspect.signature(init).parameters
        for name, p in signature.items():
            if name != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
                params.setdefault(name, p)
        if not any(p.kind == p.VAR_KEYWORD for p in signature.values()):
            break
    return params


def actor_heads(algo: type) -> list[str | None]:
    """Every actor head the algorithm's policy can build: both where it takes ``actor_head``, else [None] (its
    one head)."""
    return list(ACTOR_HEADS) if "actor_head" in policy_parameters(algo) else [None]


def small_policy_kwargs(algo: type, actor_head: str | None = None, **extra: Any) -> dict[str, Any]:
    """``policy_kwargs`` for a small, fast model of any algorithm, read from its policy's constructor:
    ``value_hidden=(32, 32)`` where accepted and, for every ``*actor_kwargs`` parameter, ``hidden=(32, 32)``
    (plus ``n_couplings=2`` for flow heads, and a 32-wide context encoder where the policy's defaults have one).
    ``extra`` entries are kept where the policy accepts them."""
    params = policy_parameters(algo)
    # A policy that stands for a head's settings (NF-GCBC's flow) says so in ``default_actor_kwargs``.
    defaults = getattr(policy_class(algo), "default_actor_kwargs", {})
    head = actor_head
    if head is None and "actor_head" in params:
        head = params["actor_head"].default
    if head is None and "n_couplings" in defaults:
        head = "flow"
    kwargs: dict[str, Any] = {}
    if actor_head is not None:
        kwargs["actor_head"] = actor_head
    if "value_hidden" in params:
        kwargs["value_hidden"] = SMALL_HIDDEN
    for name in params:
        if name == "actor_kwargs" or name.endswith("_actor_kwargs"):
            kwargs[name] = dict(hidden=SMALL_HIDDEN, **({"n_couplings": SMALL_COUPLINGS} if head == "flow" else {}))
            if defaults.get("context_encoder"):
                kwargs[name]["context_encoder"] = SMALL_HIDDEN[:1]
    kwargs.update({k: v for k, v in extra.items() if k in params})
    return kwargs


def small_algo_model(algo: type, dataset: GoalDataset | None, actor_head: str | None = None,
                     policy_kwargs: dict[str, Any] | None = None, **kwargs: Any) -> Any:
    """A small model of any algorithm on ``dataset``: batch 32, seed 0, the sizes of :func:`small_policy_kwargs`."""
    kwargs.setdefault("batch_size", 32)
    kwargs.setdefault("seed", 0)
    kwargs.setdefault("device", "cpu")
    return algo(dataset=dataset, policy_kwargs=small_policy_kwargs(algo, actor_head, **(policy_kwargs or {})), **kwargs)


def perturbed(model: Any, scale: float = 0.1, seed: int = 0) -> Any:
    """Trained-looking weights: the flows' zero-initialised last layers would hide errors (every action 0).

    :param model: an algorithm (its policy is perturbed) or any module
    """
    g = th.Generator().manual_seed(seed)
    with th.no_grad():
        for p in getattr(model, "policy", model).parameters():
            p.add_(scale * th.randn(p.shape, generator=g))
    return model


# ---- a Python without torch ---------------------------------------------------------------------------------
#: What a deployment board lacks: a script run by :func:`run_without_torch` cannot import these.
BLOCKED_MODULES = ("torch", "gymnasium", "stable_baselines3", "scipy")

_BLOCKER = textwrap.dedent(
    """
    import sys
    class _Block:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in {blocked!r}:
                raise ImportError("blocked: " + name)
    sys.meta_path.insert(0, _Block())
    """
)


def run_without_torch(script: str, timeout: float = 120) -> str:
    """Run ``script`` in a fresh interpreter where torch, gymnasium, SB3 and SciPy cannot be imported; its stdout.
    The script fails if any of them got imported anyway."""
    check = f"\nassert not {{m.split('.')[0] for m in sys.modules}} & set({BLOCKED_MODULES!r}), 'blocked module'\n"
    source = _BLOCKER.format(blocked=BLOCKED_MODULES) + textwrap.dedent(script) + check
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # this checkout's sb3_nfhiql first
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")])))
    proc = subprocess.run([sys.executable, "-c", source], capture_output=True, text=True, timeout=timeout, env=env)
    assert proc.returncode == 0, f"the torch-free script failed:\n{proc.stderr}"
    return proc.stdout


SMALL = dict(
    value_hidden=(64, 64),
    high_actor_kwargs=dict(n_couplings=2, hidden=(32, 32)),
    low_actor_kwargs=dict(n_couplings=2, hidden=(32, 32)),
)
SMALL_GAUSSIAN = dict(
    value_hidden=(64, 64), high_actor_kwargs=dict(hidden=(32, 32)), low_actor_kwargs=dict(hidden=(32, 32))
)


def small_model(dataset: GoalDataset, cls: type | None = None, **kwargs: Any) -> Any:
    """A small NFHIQL (or ``cls``: HIQL) on ``dataset``, seed 0 unless given."""
    from sb3_nfhiql import NFHIQL

    cls = NFHIQL if cls is None else cls
    policy_kwargs = dict(SMALL if cls is NFHIQL else SMALL_GAUSSIAN, **kwargs.pop("policy_kwargs", {}))
    kwargs.setdefault("seed", 0)
    return cls(dataset=dataset, batch_size=64, subgoal_steps=5, policy_kwargs=policy_kwargs, **kwargs)
