"""Guarantees: clear errors before work, non-finite faults stop training, checkpoints survive, runs reproduce."""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import textwrap
import zipfile

import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback

import sb3_nfhiql
from sb3_nfhiql import NFHIQL, load_dataset
from sb3_nfhiql.common.utils import CheckpointError, NonFiniteError

from conftest import PointGoalEnv, small_model


def params_equal(a: NFHIQL, b: NFHIQL) -> bool:
    return all(th.equal(x, y) for x, y in zip(a.policy.state_dict().values(), b.policy.state_dict().values()))


# ---- reproducibility ------------------------------------------------------------------------------------
def test_same_seed_same_parameters_bit_for_bit(small_point_dataset) -> None:
    a = small_model(small_point_dataset).learn(25)
    b = small_model(small_point_dataset).learn(25)
    assert params_equal(a, b)
    assert not params_equal(a, small_model(small_point_dataset, seed=1).learn(25))


def test_same_seed_same_evaluation(small_point_dataset) -> None:
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import DummyVecEnv

    model = small_model(small_point_dataset).learn(10)
    results = []
    for _ in range(2):
        env = DummyVecEnv([lambda: PointGoalEnv(max_steps=15) for _ in range(2)])
        env.seed(3)
        results.append(evaluate_policy(model, env, n_eval_episodes=4, deterministic=True, return_episode_rewards=True))
    assert results[0] == results[1]


# ---- checkpoints ----------------------------------------------------------------------------------------
class StopAt(BaseCallback):
    def __init__(self, step: int) -> None:
        super().__init__()
        self.step = step

    def _on_step(self) -> bool:
        return self.num_timesteps < self.step


def test_resume_continues_exactly(small_point_dataset, tmp_path) -> None:
    """load + learn(reset_num_timesteps=False) == one uninterrupted run: optimiser, targets, schedule, RNG."""
    schedule = dict(learning_rate=lambda progress: 1e-3 * progress)
    straight = small_model(small_point_dataset, **schedule).learn(40)

    interrupted = small_model(small_point_dataset, **schedule)
    interrupted.learn(40, callback=[CheckpointCallback(20, str(tmp_path)), StopAt(20)])
    assert interrupted.num_timesteps == 20
    resumed = NFHIQL.load(tmp_path / "rl_model_20_steps.zip", dataset=small_point_dataset, custom_objects=schedule)
    assert resumed.num_timesteps == 20
    resumed.learn(20, reset_num_timesteps=False)
    assert resumed.num_timesteps == 40
    assert params_equal(straight, resumed)
    opt_a, opt_b = straight.policy.optimizer.state_dict(), resumed.policy.optimizer.state_dict()
    for sa, sb in zip(opt_a["state"].values(), opt_b["state"].values()):
        assert all(th.equal(sa[k], sb[k]) for k in sa)


def test_saves_are_atomic_and_refuse_non_finite(small_point_dataset, tmp_path) -> None:
    model = small_model(small_point_dataset).learn(5)
    path = tmp_path / "model.zip"
    model.save(path)
    good = path.read_bytes()
    with th.no_grad():
        next(model.policy.value.parameters()).fill_(float("nan"))
    with pytest.raises(NonFiniteError, match="refusing to save"):
        model.save(path)
    assert path.read_bytes() == good
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.zip"], "no temporary file left behind"


def test_non_finite_loss_stops_with_the_step_named(small_point_dataset, tmp_path) -> None:
    model = small_model(small_point_dataset)
    model.learn(4, callback=CheckpointCallback(4, str(tmp_path)), log_interval=2)
    checkpoint = (tmp_path / "rl_model_4_steps.zip").read_bytes()
    with th.no_grad():
        for p in model.policy.goal_rep.parameters():
            p.fill_(float("inf"))
    with pytest.raises(NonFiniteError, match=r"value_loss is nan at gradient step 6"):
        model.learn(4, callback=CheckpointCallback(4, str(tmp_path)), log_interval=2, reset_num_timesteps=False)
    assert (tmp_path / "rl_model_4_steps.zip").read_bytes() == checkpoint
    assert not (tmp_path / "rl_model_8_steps.zip").exists()


KILL_SCRIPT = textwrap.dedent(
    """
    import sys, time, zipfile
    sys.path.insert(0, {tests!r})
    from conftest import point_dataset
    from conftest import small_model
    model = small_model(point_dataset(num_episodes=4)).learn(3)
    model.save({path!r})
    print("saved", flush=True)
    original = zipfile.ZipFile.writestr
    def slow_writestr(self, *args, **kwargs):
        print("writing", flush=True)
        time.sleep(60)
        return original(self, *args, **kwargs)
    zipfile.ZipFile.writestr = slow_writestr
    model.learn(3, reset_num_timesteps=False)
    model.save({path!r})
    """
)


def test_killed_during_checkpoint_write_keeps_previous(tmp_path) -> None:
    path = str(tmp_path / "ckpt.zip")
    script = KILL_SCRIPT.format(tests=os.path.dirname(__file__), path=path)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "saved"
        assert proc.stdout.readline().strip() == "writing"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    model = NFHIQL.load(path)
    assert model.num_timesteps == 3, "the checkpoint written before the kill is the one on disk"


def test_truncated_or_corrupted_zip_is_a_clear_error(small_point_dataset, tmp_path) -> None:
    model = small_model(small_point_dataset)
    path = tmp_path / "m.zip"
    model.save(path)
    data = path.read_bytes()
    (tmp_path / "truncated.zip").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated.zip.*truncated or corrupted"):
        NFHIQL.load(tmp_path / "truncated.zip")
    (tmp_path / "text.zip").write_text("not a model")
    with pytest.raises(CheckpointError, match="text.zip"):
        NFHIQL.load(tmp_path / "text.zip")
    with zipfile.ZipFile(tmp_path / "other.zip", "w") as zf:
        zf.writestr("readme.txt", "hello")
    with pytest.raises(CheckpointError, match="'data' and 'policy.pth'"):
        NFHIQL.load(tmp_path / "other.zip")
    with pytest.raises(FileNotFoundError, match="missing.zip"):
        NFHIQL.load(tmp_path / "missing.zip")


def test_load_with_mismatched_env_is_a_clear_error(small_point_dataset, tmp_path) -> None:
    from conftest import wide_goal_env as _wide_env

    small_model(small_point_dataset).save(tmp_path / "m.zip")
    with pytest.raises(ValueError, match="Observation spaces do not match"):
        NFHIQL.load(tmp_path / "m.zip", env=_wide_env())


def test_missing_dataset_path_is_a_clear_error(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match="nowhere.npz"):
        load_dataset(tmp_path / "nowhere.npz")
    with pytest.raises(FileNotFoundError, match="nowhere.npz"):
        NFHIQL(dataset=str(tmp_path / "nowhere.npz"))


def test_fraction_out_of_range_is_named(small_point_dataset) -> None:
    for bad in (0.0, 1.5, -1):
        with pytest.raises(ValueError, match="fraction"):
            load_dataset(small_point_dataset, fraction=bad)


def test_awr_weights_stay_clipped_and_log_scales_bounded(small_point_dataset) -> None:
    model = small_model(small_point_dataset, high_alpha=1000.0, low_alpha=1000.0)
    model.learn(30)
    batch = model.sampler.sample(512)
    _, info = model.compute_losses(batch)
    assert float(info["high_actor/weight_mean"]) <= 100.0 and float(info["low_actor/weight_mean"]) <= 100.0
    assert float(info["high_actor/weight_clipped"]) > 0.0, "alpha 1000 must push some weights to the clip"
    bound = 2.0  # the flows' default soft clamp of the log-scale
    assert (
        float(info["high_actor/max_log_scale"]) <= bound + 1e-6
        and float(info["low_actor/max_log_scale"]) <= bound + 1e-6
    )


def test_unknown_environment_is_named() -> None:
    from sb3_nfhiql import make_goal_env

    with pytest.raises(Exception, match="no-such-env"):
        make_goal_env("no-such-env-v0")


def test_zip_with_other_networks_gets_a_clear_error(small_point_dataset, tmp_path) -> None:
    """A 0.1.0 zip (LayerNorm before GELU: other state-dict keys) must say what is wrong, not dump torch's error."""
    import json

    model = small_model(small_point_dataset)
    assert model.package_version == sb3_nfhiql.__version__
    model.save(tmp_path / "new.zip")
    with zipfile.ZipFile(tmp_path / "new.zip") as src, zipfile.ZipFile(tmp_path / "old.zip", "w") as dst:
        for item in src.infolist():
            content = src.read(item.filename)
            if item.filename == "manifest.json":  # 0.1.0 wrote none
                continue
            if item.filename == "data":
                data = json.loads(content)
                del data["package_version"]
                content = json.dumps(data).encode()
            elif item.filename == "policy.pth":
                state = th.load(io.BytesIO(content))
                state = {k.replace("goal_rep.net.2.", "goal_rep.net.1."): v for k, v in state.items()}
                buffer = io.BytesIO()
                th.save(state, buffer)
                content = buffer.getvalue()
            dst.writestr(item, content)
    with pytest.raises(CheckpointError, match=r"no sb3-nfhiql manifest .written by sb3-nfhiql 0.1.0 or earlier"):
        NFHIQL.load(tmp_path / "old.zip")
    with pytest.warns(UserWarning, match="allow_pickle"), pytest.raises(
        CheckpointError, match=r"written by sb3-nfhiql 0.1.0 or earlier.*changed in 0.2.0"
    ):
        NFHIQL.load(tmp_path / "old.zip", allow_pickle=True)
    assert NFHIQL.load(tmp_path / "new.zip").package_version == sb3_nfhiql.__version__
