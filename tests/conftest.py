"""Small synthetic data shared by the tests: a 2-D point moving in the unit square, no simulator needed."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from sb3_nfhiql.common.dataset import GoalDataset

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
