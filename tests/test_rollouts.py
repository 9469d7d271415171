"""``sb3-nfhiql plot-rollouts``: the episodes it draws are the ones ``enjoy`` evaluates, subgoals are drawn where
they point, and the PNG says what it holds (checked through its text chunk, not its pixels)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch as th
from PIL import Image

from sb3_nfhiql.algos import get_algo
from sb3_nfhiql.cli import main
from sb3_nfhiql.envs import make_goal_env
from sb3_nfhiql.envs.maze_oracle import MazeOracle, MazeOraclePolicy
from sb3_nfhiql.evaluation import evaluate_goal_reaching
from sb3_nfhiql.rollouts import SubgoalDecoder, draw_rollouts, free_cell_grid, maze_of, record_rollouts

ENV = "pointmaze-medium-navigate-v0"
TINY = ('policy_kwargs:dict(value_hidden=(32, 32), high_actor_kwargs=dict(n_couplings=2, hidden=(16, 16)), '
        'low_actor_kwargs=dict(n_couplings=2, hidden=(16, 16)))')


@pytest.fixture(scope="module")
def maze() -> MazeOracle:
    env = make_goal_env(ENV)
    try:
        return maze_of(env, ENV)
    finally:
        env.close()


def test_the_episodes_are_those_enjoy_evaluates_with_one_env(maze) -> None:
    """Same seed and episodes per task: the same successes and lengths, episode by episode (a noisy oracle, so
    episodes differ in length and some fail within the short limit)."""
    oracle = MazeOraclePolicy(maze, noise=0.0)
    kwargs = {"max_episode_steps": 120}
    rollouts, _ = record_rollouts(oracle, ENV, (1, 3), episodes_per_task=3, seed=7, env_kwargs=kwargs)
    result = evaluate_goal_reaching(oracle, ENV, task_ids=(1, 3), episodes_per_task=3, n_envs=1, seed=7,
                                    env_kwargs=kwargs)
    assert [r.task for r in rollouts] == [1, 1, 1, 3, 3, 3]
    assert [r.success for r in rollouts] == result.successes.ravel().tolist()
    assert [len(r.positions) - 1 for r in rollouts] == result.episode_lengths.ravel().tolist()
    assert len(set(len(r.positions) for r in rollouts)) > 1  # not all cut at the time limit
    for r in rollouts:
        assert r.subgoals == []  # the oracle plans none
        # a reached goal is where the path ends
        assert (np.linalg.norm(r.positions[-1] - r.goal) < 1.0) == r.success


def test_a_state_subgoal_maps_back_exactly_and_a_rep_subgoal_to_the_goal_it_encodes(small_point_dataset, maze):
    algo = get_algo("nfhiql")
    kwargs = dict(value_hidden=(16, 16), high_actor_kwargs=dict(n_couplings=2, hidden=(8,)),
                  low_actor_kwargs=dict(n_couplings=2, hidden=(8,)))
    grid = free_cell_grid(maze)
    assert len(grid) == 16 * len(maze.free_cells)
    assert (maze.grid[tuple(maze.cell_of(grid).T)] == 0).all()  # every candidate in a free cell
    obs = np.array([8.3, 16.7], np.float32)
    for space in ("state", "rep"):
        model = algo("MultiInputPolicy", dataset=small_point_dataset, subgoal_space=space, batch_size=8, seed=0,
                     device="cpu", policy_kwargs=kwargs)
        policy, target = model.policy, grid[37]
        decode = SubgoalDecoder(policy, grid)
        with th.no_grad():
            goal = th.as_tensor(target[None])
            if space == "state":
                z = policy.state_subgoal(goal)
            else:
                z = policy.goal_rep(policy.scale_obs(th.as_tensor(obs[None])), policy.scale_goal(goal))
        np.testing.assert_allclose(decode(obs, z[0].numpy(), grid[:1]), target, atol=1e-5)


def test_plot_rollouts_finds_the_run_and_draws_every_task(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.setenv("SB3_NFHIQL_DATA_DIR", str(tmp_path / "data"))
    logs, out = tmp_path / "logs", tmp_path / "rollouts.png"
    assert main(["train", "--env", ENV, "-n", "4", "--dataset-episodes", "2", "--eval-freq", "0", "--no-final-eval",
                 "-f", str(logs), "--threads", "1", "--no-progress", "-v", "0", "-params", "batch_size:8",
                 TINY[:-1] + ", subgoal_update_interval=1)"]) == 0
    assert main(["plot-rollouts", "--env", ENV, "-f", str(logs), "--eval-episodes", "2", "--tasks", "1", "3",
                 "--eval-env-kwargs", "max_episode_steps:23", "--subgoal-every", "5", "-o", str(out)]) == 0
    assert "0/4 episodes reached their goal" in capsys.readouterr().out
    with Image.open(out) as image:
        assert image.format == "PNG" and image.size[0] > 1.5 * image.size[1]  # two panels side by side
        drawn = json.loads(image.info["Description"])
    assert list(drawn) == ["1", "3"]
    for task in drawn.values():
        assert task["episodes"] == 2 and task["reached"] == 0 and task["steps"] == [23, 23]
        # re-planned every step, drawn at steps 0, 5, 10, 15, 20
        assert task["subgoals"] == [5, 5]


@pytest.mark.parametrize(("extra", "message"), [
    (["--n-eval-envs", "4"], "--n-eval-envs: plot-rollouts runs one env per task, expected 1 or nothing, found 4"),
    (["-o", "rollouts.pdf"], "--output: expected a .png file name, found 'rollouts.pdf'"),
    (["--subgoal-every", "0"], "--subgoal-every"),
])
def test_bad_flags_are_one_line_before_any_work(tmp_path, extra, message, capsys) -> None:
    assert main(["plot-rollouts", "--env", ENV, "-f", str(tmp_path / "none"), *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_a_map_is_needed(tmp_path) -> None:
    class NotAMaze:
        unwrapped = object()

    with pytest.raises(ValueError, match="--env: expected a maze env .* found 'cube-single-play-v0'"):
        maze_of(NotAMaze(), "cube-single-play-v0")
    with pytest.raises(ValueError, match="--eval-episodes"):
        record_rollouts(None, ENV, episodes_per_task=0)


def test_drawing_writes_atomically(tmp_path, maze) -> None:
    rollouts, _ = record_rollouts(MazeOraclePolicy(maze), ENV, (2,), episodes_per_task=1,
                                  env_kwargs={"max_episode_steps": 10})
    out = draw_rollouts(rollouts, maze, tmp_path / "sub" / "r.png")
    assert out.is_file() and sorted(p.name for p in out.parent.iterdir()) == ["r.png"]
