"""Goal-reaching evaluation with OGBench's protocol (5 tasks, a time limit per env, success at the goal), and a
callback that runs it during training.

For each task id, ``episodes_per_task`` episodes are run in a VecEnv of ``n_envs`` goal envs pinned to that task
(:func:`sb3_nfhiql.envs.make_goal_env` injects the task on every reset, auto-resets included). The episodes are
divided among the envs beforehand, as in SB3's ``evaluate_policy``: counting the first episodes to finish would
favour short (successful) ones.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import time
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv


@dataclasses.dataclass
class GoalEvalResult:
    """Outcome of :func:`evaluate_goal_reaching`.

    :param env_id: the evaluated env
    :param task_ids: evaluated task ids, in row order of the arrays below
    :param successes: bool ``[n_tasks, episodes_per_task]``
    :param episode_lengths: int ``[n_tasks, episodes_per_task]``
    :param episode_returns: float ``[n_tasks, episodes_per_task]`` (the env's own rewards)
    :param videos: task id -> path of the recorded video, for the tasks that were recorded
    :param wall_time: seconds the evaluation took
    """

    env_id: str
    task_ids: tuple[int, ...]
    successes: np.ndarray
    episode_lengths: np.ndarray
    episode_returns: np.ndarray
    videos: dict[int, str] = dataclasses.field(default_factory=dict)
    wall_time: float = 0.0

    @property
    def task_success_rates(self) -> np.ndarray:
        """Success rate per task ``[n_tasks]``."""
        return self.successes.mean(axis=1)

    @property
    def task_mean_lengths(self) -> np.ndarray:
        """Mean episode length per task ``[n_tasks]``."""
        return self.episode_lengths.mean(axis=1)

    @property
    def overall_success(self) -> float:
        """OGBench's figure: mean over tasks of the per-task success rate."""
        return float(self.task_success_rates.mean())

    def success_by_task(self) -> dict[int, float]:
        return {t: float(s) for t, s in zip(self.task_ids, self.task_success_rates)}

    def as_dict(self) -> dict[str, Any]:
        """Plain summary (JSON-friendly)."""
        return {
            "env_id": self.env_id,
            "overall_success": self.overall_success,
            "success_by_task": self.success_by_task(),
            "mean_length_by_task": {t: float(x) for t, x in zip(self.task_ids, self.task_mean_lengths)},
            "episodes_per_task": int(self.successes.shape[1]),
            "wall_time": self.wall_time,
        }

    def __str__(self) -> str:
        per_task = ", ".join(f"task{t}={s:.2f}" for t, s in self.success_by_task().items())
        return f"{self.env_id}: success {self.overall_success:.3f} ({per_task})"


def _save_video(frames: list[np.ndarray], path: pathlib.Path, fps: int) -> None:
    import imageio

    path.parent.mkdir(parents=True, exist_ok=True)
    frames = [np.asarray(f, dtype=np.uint8) for f in frames]
    h, w = frames[0].shape[:2]
    # ffmpeg's default resizes frames to multiples of 16 (with a warning); even sizes are enough for yuv420p.
    extra = {"macro_block_size": 1} if h % 2 == 0 and w % 2 == 0 and path.suffix == ".mp4" else {}
    imageio.mimsave(str(path), frames, fps=fps, **extra)


def _run_task(
    model: Any,
    vec_env: VecEnv,
    episodes: int,
    deterministic: bool,
    seed: int | None,
    record: bool,
    progress: Any | None,
) -> tuple[list[bool], list[int], list[float], list[np.ndarray]]:
    n_envs = vec_env.num_envs
    counts = np.zeros(n_envs, dtype=int)
    targets = np.array([(episodes + i) // n_envs for i in range(n_envs)], dtype=int)
    cur_lengths = np.zeros(n_envs, dtype=int)
    cur_returns = np.zeros(n_envs, dtype=np.float64)
    successes: list[bool] = []
    lengths: list[int] = []
    returns: list[float] = []
    frames: list[np.ndarray] = []

    def grab_frame() -> bool:
        try:
            frame = vec_env.env_method("render", indices=[0])[0]
        except Exception as exc:  # noqa: BLE001 (any GL / renderer failure)
            warnings.warn(f"video recording skipped: rendering failed ({type(exc).__name__}: {exc})", stacklevel=3)
            return False
        if frame is None:
            warnings.warn("video recording skipped: the env's render() returned None", stacklevel=3)
            return False
        frames.append(np.asarray(frame))
        return True

    if seed is not None:
        vec_env.seed(seed)
    obs = vec_env.reset()
    recording = record and grab_frame()
    states = None
    episode_starts = np.ones(n_envs, dtype=bool)
    while (counts < targets).any():
        actions, states = model.predict(obs, state=states, episode_start=episode_starts, deterministic=deterministic)
        obs, rewards, dones, infos = vec_env.step(actions)
        cur_lengths += 1
        cur_returns += rewards
        for i in range(n_envs):
            if counts[i] < targets[i] and dones[i]:
                successes.append(bool(infos[i].get("is_success", False)))
                lengths.append(int(cur_lengths[i]))
                returns.append(float(cur_returns[i]))
                counts[i] += 1
                if progress is not None:
                    progress.update(1)
            if dones[i]:
                cur_lengths[i] = 0
                cur_returns[i] = 0.0
        episode_starts = dones.astype(bool)
        if recording:
            # After the step that ends env 0's first episode, the VecEnv has already auto-reset it.
            recording = not dones[0] and grab_frame()
    return successes, lengths, returns, frames


def evaluate_goal_reaching(
    model: Any,
    env_id: str,
    task_ids: Sequence[int] = (1, 2, 3, 4, 5),
    episodes_per_task: int = 50,
    deterministic: bool = True,
    n_envs: int = 1,
    seed: int | None = 0,
    env_kwargs: dict[str, Any] | None = None,
    progress_bar: bool = False,
    render_video_dir: str | os.PathLike | None = None,
    vec_env_cls: type[VecEnv] | None = None,
    video_fps: int = 30,
) -> GoalEvalResult:
    """Success rate of ``model`` on the fixed evaluation tasks of a goal env (OGBench protocol).

    :param model: anything with SB3's ``predict(observation, state=None, episode_start=None, deterministic=...)``
        on a batch of Dict observations, returning ``(actions, state)``; ``state`` is passed back as in SB3's
        ``evaluate_policy`` (RecurrentPPO convention), ``episode_start`` is a bool array, one entry per env
    :param env_id: goal env id (see :func:`sb3_nfhiql.envs.make_goal_env`)
    :param task_ids: task ids to evaluate (OGBench: 1..5)
    :param episodes_per_task: episodes per task, counted exactly
    :param deterministic: passed to ``predict``
    :param n_envs: envs run in parallel per task
    :param seed: seed of the envs' first reset for each task (task ``k``-th in order uses ``seed + 1000 * k``);
        None leaves the envs unseeded
    :param env_kwargs: passed to :func:`~sb3_nfhiql.envs.make_goal_env` (``max_episode_steps``, env options, ...)
    :param progress_bar: show a tqdm bar over all episodes
    :param render_video_dir: if given, record env 0's first episode of each task as ``<env>-task<i>.mp4`` there
        (needs an offscreen GL, e.g. ``MUJOCO_GL=egl``; skipped with a warning when rendering fails). Frames are
        taken at reset and after each step but the last, which the VecEnv's auto-reset has already replaced.
    :param vec_env_cls: ``DummyVecEnv`` (default) or ``SubprocVecEnv``
    :param video_fps: frame rate of the videos
    :return: per-task and per-episode results
    """
    from sb3_nfhiql.envs.goal_env import GoalEnvFactory

    if episodes_per_task < 1 or n_envs < 1:
        raise ValueError(f"expected episodes_per_task >= 1 and n_envs >= 1, found {episodes_per_task}, {n_envs}")
    task_ids = tuple(int(t) for t in task_ids)
    if not task_ids:
        raise ValueError("task_ids: expected at least one task id")
    n_envs = min(n_envs, episodes_per_task)
    env_kwargs = dict(env_kwargs or {})
    video_dir = pathlib.Path(render_video_dir) if render_video_dir is not None else None
    if video_dir is not None and ("PointMaze_" in env_id or "AntMaze_" in env_id):
        env_kwargs.setdefault("render_mode", "rgb_array")  # gymnasium-robotics renders nothing by default
    vec_env_cls = vec_env_cls or DummyVecEnv
    start = time.perf_counter()
    # One VecEnv for all tasks: building manipulation envs takes seconds, switching the task is free.
    vec_env = vec_env_cls([GoalEnvFactory(env_id, task_id=task_ids[0], **env_kwargs) for _ in range(n_envs)])
    successes, lengths, returns, videos = [], [], [], {}
    progress = None
    if progress_bar:
        from tqdm.auto import tqdm

        progress = tqdm(total=len(task_ids) * episodes_per_task, desc=f"eval {env_id}", unit="ep")
    record = video_dir is not None
    try:
        for k, task in enumerate(task_ids):
            vec_env.env_method("set_task", task)
            task_seed = None if seed is None else seed + 1000 * k
            s, ln, r, frames = _run_task(model, vec_env, episodes_per_task, deterministic, task_seed, record, progress)
            successes.append(s)
            lengths.append(ln)
            returns.append(r)
            if record and frames:
                path = video_dir / f"{env_id.replace('/', '_')}-task{task}.mp4"  # type: ignore[operator]
                try:
                    _save_video(frames, path, video_fps)
                    videos[task] = str(path)
                except Exception as exc:  # noqa: BLE001 (missing codec, unwritable folder, ...)
                    warnings.warn(f"video recording skipped: writing {path} failed ({exc})", stacklevel=2)
                    record = False
            elif record:
                record = False  # rendering failed once (already warned): do not retry every task
    finally:
        if progress is not None:
            progress.close()
        vec_env.close()
    return GoalEvalResult(
        env_id=env_id,
        task_ids=task_ids,
        successes=np.array(successes, dtype=bool),
        episode_lengths=np.array(lengths, dtype=np.int64),
        episode_returns=np.array(returns, dtype=np.float64),
        videos=videos,
        wall_time=time.perf_counter() - start,
    )


class GoalEvalCallback(BaseCallback):
    """Run :func:`evaluate_goal_reaching` every ``eval_freq`` calls (gradient steps for an offline algorithm).

    Logs ``eval/success``, ``eval/success_task_<i>`` and ``eval/mean_ep_length``; keeps the best model as
    ``best_model.zip`` in ``best_model_save_path`` (written to a temporary file in the same folder, then renamed);
    writes ``evaluations.npz`` at ``log_path`` in rl-zoo3's format (``timesteps``, ``results``, ``ep_lengths``,
    ``successes``, one row per evaluation; plus ``task_successes`` ``[n_evals, n_tasks]``).

    :param env_id: goal env id
    :param eval_freq: evaluate every this many calls (0 or less: never)
    :param task_ids: task ids
    :param episodes_per_task: episodes per task
    :param deterministic: passed to ``predict``
    :param n_envs: envs per task
    :param seed: evaluation seed (the same at each evaluation, so evaluations are comparable)
    :param env_kwargs: passed to the goal env
    :param best_model_save_path: folder of ``best_model.zip`` (None: not saved)
    :param log_path: folder of ``evaluations.npz`` (None: not written)
    :param callback_on_new_best: callback run when a new best success rate is reached
    :param render_video_dir: record one episode per task at each evaluation (in a ``<timesteps>`` subfolder)
    :param verbose: 0 silent, 1 one line per evaluation
    :param eval_kwargs: other arguments for :func:`evaluate_goal_reaching`
    """

    def __init__(
        self,
        env_id: str,
        eval_freq: int = 100_000,
        task_ids: Sequence[int] = (1, 2, 3, 4, 5),
        episodes_per_task: int = 50,
        deterministic: bool = True,
        n_envs: int = 1,
        seed: int | None = 0,
        env_kwargs: dict[str, Any] | None = None,
        best_model_save_path: str | os.PathLike | None = None,
        log_path: str | os.PathLike | None = None,
        callback_on_new_best: BaseCallback | None = None,
        render_video_dir: str | os.PathLike | None = None,
        verbose: int = 1,
        eval_kwargs: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(verbose=verbose)
        self.env_id = env_id
        self.eval_freq = eval_freq
        self.task_ids = tuple(task_ids)
        self.episodes_per_task = episodes_per_task
        self.deterministic = deterministic
        self.n_envs = n_envs
        self.seed = seed
        self.env_kwargs = env_kwargs
        self.best_model_save_path = pathlib.Path(best_model_save_path) if best_model_save_path is not None else None
        self.log_path = pathlib.Path(log_path) if log_path is not None else None
        self.callback_on_new_best = callback_on_new_best
        if callback_on_new_best is not None:
            callback_on_new_best.parent = self
        self.render_video_dir = render_video_dir
        self.eval_kwargs = dict(eval_kwargs or {})
        self.best_success = -np.inf
        self.calls_before = 0
        self.last_result: GoalEvalResult | None = None
        self.eval_seconds = 0.0  # wall time of every evaluation, writing included (not training time)
        self.evaluations_timesteps: list[int] = []
        self.evaluations_results: list[np.ndarray] = []
        self.evaluations_length: list[np.ndarray] = []
        self.evaluations_successes: list[np.ndarray] = []
        self.evaluations_task_successes: list[np.ndarray] = []

    def _init_callback(self) -> None:
        if self.best_model_save_path is not None:
            self.best_model_save_path.mkdir(parents=True, exist_ok=True)
        if self.log_path is not None:
            self.log_path.mkdir(parents=True, exist_ok=True)
        if self.callback_on_new_best is not None:
            self.callback_on_new_best.init_callback(self.model)

    def _on_step(self) -> bool:
        # Calls before a resume count too: a resumed run evaluates at the same steps as one that never stopped.
        if self.eval_freq > 0 and (self.n_calls + self.calls_before) % self.eval_freq == 0:
            return self.evaluate()
        return True

    def evaluate(self) -> bool:
        """Evaluate now, log, save; returns False when ``callback_on_new_best`` asks to stop training."""
        started = time.perf_counter()
        try:
            return self._evaluate()
        finally:
            self.eval_seconds += time.perf_counter() - started

    def _evaluate(self) -> bool:
        video_dir = None
        if self.render_video_dir is not None:
            video_dir = pathlib.Path(self.render_video_dir) / str(self.num_timesteps)
        result = evaluate_goal_reaching(
            self.model,
            self.env_id,
            task_ids=self.task_ids,
            episodes_per_task=self.episodes_per_task,
            deterministic=self.deterministic,
            n_envs=self.n_envs,
            seed=self.seed,
            env_kwargs=self.env_kwargs,
            render_video_dir=video_dir,
            **self.eval_kwargs,
        )
        self.last_result = result
        success = result.overall_success
        self.evaluations_timesteps.append(self.num_timesteps)
        self.evaluations_results.append(result.episode_returns.ravel())
        self.evaluations_length.append(result.episode_lengths.ravel())
        self.evaluations_successes.append(result.successes.ravel())
        self.evaluations_task_successes.append(result.task_success_rates)
        if self.log_path is not None:
            self._write_evaluations()

        self.logger.record("eval/success", success)
        for task, rate in result.success_by_task().items():
            self.logger.record(f"eval/success_task_{task}", rate)
        self.logger.record("eval/mean_ep_length", float(result.episode_lengths.mean()))
        self.logger.record("eval/time", result.wall_time)
        if self.verbose >= 1:
            per_task = " ".join(f"{r:.2f}" for r in result.task_success_rates)
            print(
                f"Eval num_timesteps={self.num_timesteps}, success={success:.3f} (tasks: {per_task}), "
                f"mean length {result.episode_lengths.mean():.1f}, {result.wall_time:.1f} s"
            )
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.dump(self.num_timesteps)

        continue_training = True
        if success > self.best_success:
            self.best_success = success
            if self.best_model_save_path is not None:
                self._save_best()
                if self.verbose >= 1:
                    print(f"New best success rate {success:.3f}: saved {self.best_model_save_path / 'best_model.zip'}")
            if self.callback_on_new_best is not None:
                continue_training = self.callback_on_new_best.on_step()
        return continue_training

    def restore(self, path: str | os.PathLike, up_to: int) -> None:
        """Take back the evaluations a run wrote to ``path`` (``evaluations.npz``) at steps <= ``up_to``, and the
        best success among them: a resumed run then writes the whole curve and keeps its best model.

        :param path: an ``evaluations.npz`` written by this callback
        :param up_to: the step the run resumes from
        """
        with np.load(path, allow_pickle=False) as data:
            timesteps = np.asarray(data["timesteps"])
            keep = timesteps <= up_to
            self.evaluations_timesteps = [int(t) for t in timesteps[keep]]
            self.evaluations_results = list(np.asarray(data["results"])[keep])
            self.evaluations_length = list(np.asarray(data["ep_lengths"])[keep])
            self.evaluations_successes = list(np.asarray(data["successes"])[keep])
            self.evaluations_task_successes = list(np.asarray(data["task_successes"])[keep])
        best = self.best_evaluation()
        if best is not None:
            self.best_success = best[1]
        self.calls_before = int(up_to)

    def best_evaluation(self) -> tuple[int, float] | None:
        """The step and overall success of the best evaluation so far, the first of the highest (the one
        ``best_model.zip`` holds), or None before the first."""
        if not self.evaluations_task_successes:
            return None
        means = [float(np.mean(t)) for t in self.evaluations_task_successes]
        index = means.index(max(means))
        return self.evaluations_timesteps[index], means[index]

    def _save_best(self) -> None:
        assert self.best_model_save_path is not None
        final = self.best_model_save_path / "best_model.zip"
        tmp = self.best_model_save_path / f".best_model.{os.getpid()}.tmp.zip"
        try:
            self.model.save(tmp)
            os.replace(tmp, final)
        finally:
            if tmp.exists():
                tmp.unlink()

    def _write_evaluations(self) -> None:
        assert self.log_path is not None
        final = self.log_path / "evaluations.npz"
        tmp = self.log_path / f".evaluations.{os.getpid()}.tmp.npz"
        try:
            np.savez(
                tmp,
                timesteps=np.array(self.evaluations_timesteps),
                results=np.array(self.evaluations_results),
                ep_lengths=np.array(self.evaluations_length),
                successes=np.array(self.evaluations_successes),
                task_successes=np.array(self.evaluations_task_successes),
            )
            os.replace(tmp, final)
        finally:
            if tmp.exists():
                tmp.unlink()


__all__ = ["GoalEvalCallback", "GoalEvalResult", "evaluate_goal_reaching"]
