"""OGBench's success rules on goal vectors, vectorised, for the goal envs' ``compute_reward``.

OGBench decides success from the simulator (the agent's or ball's xy, the cubes' positions against mocap targets,
button states, drawer and window joints), never from two observations. SB3's ``HerReplayBuffer`` and ``check_env``
need it as a pure function of ``(achieved_goal, desired_goal)``, so each rule is rewritten here on the slices of the
state observation that hold those quantities, with OGBench's tolerances converted to observation units.

The rules read the goal vector the way OGBench builds it (``ogbench/locomaze/*.py``, ``compute_observation`` of
``ogbench/manipspace/envs/*.py``); :func:`ogbench_success_rule` checks the observation size against that layout, so
a change in OGBench fails loudly instead of scoring the wrong coordinates. The goal observation OGBench gives at reset
is taken two simulator steps, with actions from the env's unseeded action space, after the objects were put on their
targets, and in float32. Against the simulator's own targets, over 100 action-space seeds x 5 tasks of cube-double
and scene, cubes and drawer were off by at most 9e-5 m (locomotion goals: 1e-6 m, the float32 rounding); the window
was off by more than 2e-4 m in 3.6% of resets and by at most 4.5e-3 m, where those random steps let the arm brush it.
``test_goal_vector_matches_simulator_targets`` in ``tests/test_envs.py`` bounds them by 2e-4 m and 1e-2 m.
Tolerances are 0.04 to 1 m, so the rule and OGBench can only disagree on a state that close to a tolerance.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

# Observation layout of OGBench's manipspace envs (compute_observation): the proprioceptive part (6 joint positions,
# 6 joint velocities, effector xyz, cos and sin of its yaw, gripper opening, gripper contact) comes first.
_PROPRIO_DIM = 19
_CUBE_DIM = 9  # xyz, quaternion, cos and sin of the yaw
_XYZ_CENTER = np.array([0.425, 0.0, 0.0])  # subtracted before scaling; cancels in a difference
_XYZ_SCALER = 10.0
_DRAWER_SCALER = 18.0
_WINDOW_SCALER = 15.0
# OGBench's tolerance (metres, or metres of joint travel) for a cube on its target, the drawer and the window.
_OBJECT_TOL = 0.04


@dataclasses.dataclass(frozen=True)
class GoalPart:
    """One condition of success, on a slice of the goal vector.

    :param name: what the slice holds (for messages)
    :param start: first index of the slice
    :param stop: one past its last index
    :param tol: largest Euclidean distance between the achieved and desired slices, in observation units; ``None``
        for a one-hot state, which must match exactly (same argmax)
    """

    name: str
    start: int
    stop: int
    tol: float | None

    def reached(self, achieved: np.ndarray, desired: np.ndarray) -> np.ndarray:
        """Whether the part is reached, ``bool [...]`` over the leading axes.

        :param achieved: achieved goals ``[..., goal_dim]``, float64
        :param desired: desired goals ``[..., goal_dim]``, float64
        """
        a, d = achieved[..., self.start : self.stop], desired[..., self.start : self.stop]
        if self.tol is None:
            return np.argmax(a, axis=-1) == np.argmax(d, axis=-1)
        return np.linalg.norm(a - d, axis=-1) <= self.tol


@dataclasses.dataclass(frozen=True)
class GoalSuccessRule:
    """Success and reward of an OGBench task as functions of goal vectors.

    Success is every part reached. The reward follows OGBench's: ``float(success)`` in the goal-conditioned mode;
    in single-task mode (``reward_task_id``), ``success - 1`` for locomotion and, for manipulation, the number of
    parts reached minus the number of parts.

    :param env_name: the simulator's class, for messages
    :param goal_dim: length of a goal vector
    :param parts: the conditions of success
    :param single_task: whether the env runs OGBench's single-task reward
    :param partial_credit: whether the single-task reward counts parts (manipulation) instead of success (locomotion)
    """

    env_name: str
    goal_dim: int
    parts: tuple[GoalPart, ...]
    single_task: bool = False
    partial_credit: bool = False

    def _goals(self, achieved_goal: Any, desired_goal: Any) -> tuple[np.ndarray, np.ndarray]:
        achieved = np.asarray(achieved_goal, dtype=np.float64)
        desired = np.asarray(desired_goal, dtype=np.float64)
        for name, goals in (("achieved_goal", achieved), ("desired_goal", desired)):
            if goals.ndim == 0 or goals.shape[-1] != self.goal_dim:
                raise ValueError(
                    f"{name}: expected shape [..., {self.goal_dim}] for {self.env_name}, found {goals.shape}"
                )
        return achieved, desired

    def parts_reached(self, achieved_goal: Any, desired_goal: Any) -> np.ndarray:
        """``bool [..., n_parts]``: which parts each achieved goal reaches.

        :param achieved_goal: ``[goal_dim]`` or ``[B, goal_dim]`` (any leading axes broadcast)
        :param desired_goal: same shape as ``achieved_goal``, or broadcastable to it
        """
        achieved, desired = self._goals(achieved_goal, desired_goal)
        return np.stack([part.reached(achieved, desired) for part in self.parts], axis=-1)

    def success(self, achieved_goal: Any, desired_goal: Any) -> np.ndarray:
        """``bool [...]``: OGBench's success for each pair of goals.

        :param achieved_goal: ``[goal_dim]`` or ``[B, goal_dim]``
        :param desired_goal: same shape as ``achieved_goal``, or broadcastable to it
        """
        return self.parts_reached(achieved_goal, desired_goal).all(axis=-1)

    def reward(self, achieved_goal: Any, desired_goal: Any) -> np.ndarray:
        """``float64 [...]``: OGBench's step reward for each pair of goals.

        :param achieved_goal: ``[goal_dim]`` or ``[B, goal_dim]``
        :param desired_goal: same shape as ``achieved_goal``, or broadcastable to it
        """
        reached = self.parts_reached(achieved_goal, desired_goal)
        if self.single_task and self.partial_credit:
            return reached.sum(axis=-1).astype(np.float64) - len(self.parts)
        reward = reached.all(axis=-1).astype(np.float64)
        return reward - 1.0 if self.single_task else reward


def _locomaze_parts(env: Any) -> tuple[GoalPart, ...]:
    tol = float(env._goal_tol)
    if hasattr(env, "get_agent_ball_xy"):
        # Ball envs (antsoccer): the goal is the ball's xy, qpos[-7:-5] (the ball's free joint ends qpos), and the
        # observation is [qpos, qvel].
        start = int(env.model.nq) - 7
        return (GoalPart("ball_xy", start, start + 2, tol),)
    # Point, ant and humanoid mazes all start their observation with the agent's xy.
    return (GoalPart("agent_xy", 0, 2, tol),)


def _manipspace_parts(env: Any) -> tuple[tuple[GoalPart, ...], int]:
    parts: list[GoalPart] = []
    index = _PROPRIO_DIM
    for i in range(int(getattr(env, "_num_cubes", 0))):
        parts.append(GoalPart(f"cube_{i}_xyz", index, index + 3, _OBJECT_TOL * _XYZ_SCALER))
        index += _CUBE_DIM
    n_states = int(getattr(env, "_num_button_states", 2))
    for i in range(int(getattr(env, "_num_buttons", 0))):
        parts.append(GoalPart(f"button_{i}_state", index, index + n_states, None))
        index += n_states + 2  # one-hot state, then the joint's position and velocity
    if type(env).__name__ == "SceneEnv":
        # Scaled drawer position and velocity, then scaled window position and velocity.
        parts.append(GoalPart("drawer", index, index + 1, _OBJECT_TOL * _DRAWER_SCALER))
        parts.append(GoalPart("window", index + 2, index + 3, _OBJECT_TOL * _WINDOW_SCALER))
        index += 4
    return tuple(parts), index


def ogbench_success_rule(env: Any, goal_dim: int) -> GoalSuccessRule:
    """The success rule of an unwrapped, state-based OGBench env in task mode.

    :param env: the OGBench env (``env.unwrapped``)
    :param goal_dim: length of its observation, which is the goal vector
    :return: the rule; ``ValueError`` for an OGBench env whose rule or observation layout is not known here
    """
    name = type(env).__name__
    single_task = getattr(env, "_reward_task_id", None) is not None
    if hasattr(env, "cur_goal_xy") and hasattr(env, "_goal_tol"):
        parts = _locomaze_parts(env)
        if parts[0].stop > goal_dim:
            raise ValueError(
                f"{name}: expected a state observation of at least {parts[0].stop} values, found {goal_dim}"
            )
        return GoalSuccessRule(name, goal_dim, parts, single_task=single_task)
    if hasattr(env, "_num_cubes") or hasattr(env, "_num_buttons"):
        if getattr(env, "_mode", "task") != "task":
            raise ValueError(f"{name}: expected OGBench's 'task' mode (goals from info['goal']), found {env._mode!r}")
        parts, layout_dim = _manipspace_parts(env)
        if layout_dim != goal_dim:
            raise ValueError(
                f"{name}: expected an observation of {layout_dim} values for {len(parts)} objects in OGBench's layout, "
                f"found {goal_dim}; the success rule cannot locate the objects"
            )
        return GoalSuccessRule(name, goal_dim, parts, single_task=single_task, partial_credit=True)
    raise ValueError(
        f"{name}: no goal-vector success rule for this OGBench env (expected a locomaze or manipspace env)"
    )


__all__ = ["GoalPart", "GoalSuccessRule", "ogbench_success_rule"]
