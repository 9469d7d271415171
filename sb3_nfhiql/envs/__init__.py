"""Goal-conditioned environments (OGBench, gymnasium-robotics mazes) with a common Dict interface.

Importing this package registers ``sb3_nfhiql/<id>`` gymnasium ids (see :mod:`sb3_nfhiql.envs.goal_env`), so
rl-zoo3 can use them with ``--gym-packages sb3_nfhiql.envs``.
"""

from sb3_nfhiql.envs.goal_env import (
    GOAL_ENV_TIME_LIMITS,
    NAMESPACE,
    GoalEnvFactory,
    dataset_name_to_env_id,
    goal_env_time_limit,
    is_ogbench_id,
    is_robotics_maze_id,
    make_goal_env,
    make_goal_vec_env,
    register_goal_envs,
    registered_goal_env_ids,
)
from sb3_nfhiql.envs.goal_rewards import GoalPart, GoalSuccessRule, ogbench_success_rule
from sb3_nfhiql.envs.maze_oracle import MazeOracle, MazeOraclePolicy, RandomPolicy, bfs_distances
from sb3_nfhiql.envs.wrappers import OGBenchGoalEnv, RoboticsMazeGoalEnv, TaskSchedule, robotics_maze_tasks

register_goal_envs()

__all__ = [
    "GOAL_ENV_TIME_LIMITS",
    "NAMESPACE",
    "GoalEnvFactory",
    "GoalPart",
    "GoalSuccessRule",
    "MazeOracle",
    "MazeOraclePolicy",
    "OGBenchGoalEnv",
    "RandomPolicy",
    "RoboticsMazeGoalEnv",
    "TaskSchedule",
    "bfs_distances",
    "dataset_name_to_env_id",
    "goal_env_time_limit",
    "is_ogbench_id",
    "is_robotics_maze_id",
    "make_goal_env",
    "make_goal_vec_env",
    "ogbench_success_rule",
    "register_goal_envs",
    "registered_goal_env_ids",
    "robotics_maze_tasks",
]
