"""Goal-reaching evaluation (OGBench protocol) and its training callback."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
import zipfile

import numpy as np
import pytest
from stable_baselines3.common.logger import KVWriter, Logger

from sb3_nfhiql.envs import MazeOracle, MazeOraclePolicy, RandomPolicy, make_goal_env
from sb3_nfhiql.evaluation import GoalEvalCallback, GoalEvalResult, evaluate_goal_reaching

POINTMAZE = "pointmaze-medium-navigate-v0"


@pytest.fixture(scope="module")
def oracle() -> MazeOracle:
    return MazeOracle.from_ogbench_env(make_goal_env(POINTMAZE))


def test_oracle_solves_every_task(oracle):
    result = evaluate_goal_reaching(MazeOraclePolicy(oracle), POINTMAZE, episodes_per_task=2, n_envs=2)
    assert isinstance(result, GoalEvalResult)
    assert result.task_ids == (1, 2, 3, 4, 5)
    assert result.successes.shape == (5, 2) and result.episode_lengths.shape == (5, 2)
    assert result.overall_success == 1.0
    assert (result.episode_lengths < 400).all()
    np.testing.assert_allclose(result.task_mean_lengths, result.episode_lengths.mean(axis=1))
    assert result.as_dict()["success_by_task"] == {t: 1.0 for t in range(1, 6)}


def test_noisy_data_oracle_reaches_every_goal(oracle):
    """The dataset generator's own noisy oracle (OGBench's rule, noise 0.5) reaches every evaluation goal."""
    policy = MazeOraclePolicy(oracle, noise=0.5, direct_in_goal_cell=False, seed=0)
    result = evaluate_goal_reaching(policy, POINTMAZE, episodes_per_task=3, n_envs=3, deterministic=False)
    assert (result.task_success_rates > 0).all()
    assert result.overall_success >= 0.7


def test_random_policy_fails():
    result = evaluate_goal_reaching(RandomPolicy(2), POINTMAZE, episodes_per_task=1, n_envs=1)
    assert result.overall_success == 0.0
    assert (result.episode_lengths == 1000).all()


class _HalfOracle:
    """Env 0 follows the oracle (short successful episodes); env 1 stands still (time-limit failures)."""

    def __init__(self, oracle: MazeOracle) -> None:
        self.policy = MazeOraclePolicy(oracle)
        self.calls = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        actions, _ = self.policy.predict(observation)
        actions[1:] = 0.0
        self.calls += 1
        return actions, state


def test_episode_counting_is_per_env(oracle):
    """Counting the first finished episodes would favour env 0's fast successes; the split must be fixed."""
    result = evaluate_goal_reaching(
        _HalfOracle(oracle),
        POINTMAZE,
        task_ids=(3,),
        episodes_per_task=4,
        n_envs=2,
        env_kwargs={"max_episode_steps": 150},
    )
    assert result.successes.shape == (1, 4)
    assert result.successes.sum() == 2
    assert sorted(result.episode_lengths[0])[-2:] == [150, 150]


class _StatefulModel:
    """Checks SB3's recurrent convention: the state comes back, ``episode_start`` marks each env's new episode."""

    def __init__(self) -> None:
        self.starts: list[np.ndarray] = []
        self.states_seen: list[object] = []

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        n = len(observation["observation"])
        assert episode_start is not None and episode_start.dtype == np.bool_ and episode_start.shape == (n,)
        self.starts.append(episode_start.copy())
        self.states_seen.append(None if state is None else state.copy())
        new_state = np.zeros(n, int) if state is None else np.where(episode_start, 0, state + 1)
        return np.zeros((n, 2), np.float32), new_state


def test_predict_receives_state_and_episode_start():
    model = _StatefulModel()
    result = evaluate_goal_reaching(
        model, POINTMAZE, task_ids=(1,), episodes_per_task=2, n_envs=2, env_kwargs={"max_episode_steps": 7}
    )
    assert result.episode_lengths.tolist() == [[7, 7]]
    assert model.states_seen[0] is None
    assert model.starts[0].all()
    # Both envs end together after 7 steps (the time limit), so calls 2..7 continue the first episodes.
    assert not np.any(model.starts[1:7])
    np.testing.assert_array_equal(model.states_seen[6], [5, 5])


def test_seeded_evaluation_is_reproducible(oracle):
    kw = dict(task_ids=(2,), episodes_per_task=2, n_envs=1, deterministic=False, seed=7)
    a = evaluate_goal_reaching(MazeOraclePolicy(oracle, noise=0.5, seed=1), POINTMAZE, **kw)
    b = evaluate_goal_reaching(MazeOraclePolicy(oracle, noise=0.5, seed=1), POINTMAZE, **kw)
    np.testing.assert_array_equal(a.episode_lengths, b.episode_lengths)


def test_robotics_maze_evaluation():
    env = make_goal_env("PointMaze_UMaze-v3")
    policy = MazeOraclePolicy(MazeOracle.from_robotics_env(env), controller="pd")
    result = evaluate_goal_reaching(policy, "PointMaze_UMaze-v3", episodes_per_task=1, n_envs=1)
    assert result.overall_success == 1.0
    random_result = evaluate_goal_reaching(RandomPolicy(2), "PointMaze_UMaze-v3", task_ids=(5,), episodes_per_task=1)
    assert random_result.overall_success == 0.0


def test_video_is_written_or_skipped_with_a_warning(oracle, tmp_path):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = evaluate_goal_reaching(
            MazeOraclePolicy(oracle),
            POINTMAZE,
            task_ids=(1,),
            episodes_per_task=1,
            env_kwargs={"max_episode_steps": 4},
            render_video_dir=tmp_path,
        )
    assert result.successes.shape == (1, 1)
    skipped = [w for w in caught if "video recording skipped" in str(w.message)]
    if result.videos:
        assert os.path.getsize(result.videos[1]) > 0 and not skipped
    else:
        assert skipped


@pytest.mark.slow
def test_video_with_egl(tmp_path):
    code = (
        "from sb3_nfhiql.evaluation import evaluate_goal_reaching\n"
        "from sb3_nfhiql.envs import MazeOracle, MazeOraclePolicy, make_goal_env\n"
        "import imageio, sys\n"
        "o = MazeOracle.from_ogbench_env(make_goal_env('pointmaze-medium-navigate-v0'))\n"
        "r = evaluate_goal_reaching(MazeOraclePolicy(o), 'pointmaze-medium-navigate-v0', task_ids=(3,),\n"
        f"    episodes_per_task=1, env_kwargs=dict(max_episode_steps=10), render_video_dir={str(tmp_path)!r})\n"
        "print(len(imageio.mimread(r.videos[3], memtest=False)))\n"
    )
    env = dict(os.environ, MUJOCO_GL="egl")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    if out.returncode != 0 and "EGL" in out.stderr:
        pytest.skip(f"EGL rendering unavailable: {out.stderr[-300:]}")
    assert out.returncode == 0, out.stderr[-2000:]
    # The reset frame and one per step but the last (after it the VecEnv has already auto-reset).
    assert int(out.stdout.strip().splitlines()[-1]) == 10


class _Recorder(KVWriter):
    def __init__(self) -> None:
        self.records: list[dict] = []

    def write(self, key_values, key_excluded, step=0) -> None:
        self.records.append(dict(key_values))


class _FakeModel:
    """What a BaseCallback needs from an algorithm, plus SB3's predict / save."""

    def __init__(self, policy, logger: Logger) -> None:
        self.policy = policy
        self.logger = logger
        self.num_timesteps = 0
        self.saved: list[str] = []

    def get_env(self):
        return None

    def predict(self, *args, **kwargs):
        return self.policy.predict(*args, **kwargs)

    def save(self, path) -> None:
        with zipfile.ZipFile(path, "w") as zf:
            zf.writestr("data", f"step {self.num_timesteps}")
        self.saved.append(str(path))


def test_callback_logs_saves_and_writes_evaluations(oracle, tmp_path):
    recorder = _Recorder()
    model = _FakeModel(MazeOraclePolicy(oracle), Logger(folder=None, output_formats=[recorder]))
    callback = GoalEvalCallback(
        POINTMAZE,
        eval_freq=2,
        task_ids=(3, 5),
        episodes_per_task=2,
        n_envs=2,
        best_model_save_path=tmp_path / "best",
        log_path=tmp_path / "logs",
        verbose=0,
    )
    callback.init_callback(model)  # type: ignore[arg-type]
    for _ in range(5):
        model.num_timesteps += 1
        assert callback.on_step()
    assert len(recorder.records) == 2
    rec = recorder.records[0]
    assert rec["eval/success"] == 1.0 and rec["eval/success_task_3"] == 1.0 and rec["eval/success_task_5"] == 1.0
    assert 0 < rec["eval/mean_ep_length"] < 400
    evals = np.load(tmp_path / "logs" / "evaluations.npz")
    assert {"timesteps", "results", "ep_lengths", "successes"} <= set(evals.files)
    np.testing.assert_array_equal(evals["timesteps"], [2, 4])
    assert evals["results"].shape == evals["ep_lengths"].shape == evals["successes"].shape == (2, 4)
    assert evals["successes"].all()
    # Saved once (the second evaluation ties the best), atomically: no temporary file left behind.
    best = tmp_path / "best" / "best_model.zip"
    assert best.is_file() and len(model.saved) == 1
    assert zipfile.ZipFile(best).read("data") == b"step 2"
    assert sorted(os.listdir(tmp_path / "best")) == ["best_model.zip"]
    assert sorted(os.listdir(tmp_path / "logs")) == ["evaluations.npz"]
    assert callback.last_result is not None and callback.best_success == 1.0
