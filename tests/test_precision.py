"""``precision="bf16"``: bfloat16 matmuls with float32 master weights and float32 density algebra, refused where
the hardware lacks bfloat16; ``"fp32"`` untouched (tests/test_fingerprint.py holds it bit for bit)."""

from __future__ import annotations

import pytest
import torch as th
from torch.utils._python_dispatch import TorchDispatchMode

from sb3_nfhiql import GCBC, GCIQL, HIQL, NFHIQL
from sb3_nfhiql.common.nn import precision as precision_module
from sb3_nfhiql.common.nn.precision import bf16_unsupported, training_autocast

from conftest import small_model

CPU = th.device("cpu")
needs_bf16 = pytest.mark.skipif(bf16_unsupported(CPU) is not None, reason=str(bf16_unsupported(CPU)))
MATMULS = {"aten.mm.default", "aten.addmm.default", "aten.bmm.default", "aten.baddbmm.default"}


class OpDtypes(TorchDispatchMode):
    """Records ``(op name, output dtype)`` of every operator that runs."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: list[tuple[str, th.dtype]] = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):  # noqa: ANN001
        out = func(*args, **(kwargs or {}))
        if isinstance(out, th.Tensor):
            self.seen.append((str(func), out.dtype))
        return out


def test_unknown_precision_is_refused_before_any_work(small_point_dataset) -> None:
    with pytest.raises(ValueError, match=r"precision: expected one of \('fp32', 'bf16'\), found 'fp16'"):
        small_model(small_point_dataset, precision="fp16")


def test_bf16_refused_on_a_cpu_without_bfloat16(small_point_dataset, monkeypatch) -> None:
    monkeypatch.setattr(precision_module, "_cpu_flags", lambda: {"cpu_name": "Old CPU", "avx512_bf16": False})
    with pytest.raises(ValueError, match="precision: expected a device with bfloat16 hardware for 'bf16', found that "
                                         "Old CPU has neither AVX512-BF16 nor AMX-BF16"):
        small_model(small_point_dataset, precision="bf16")
    assert bf16_unsupported(CPU) is not None
    monkeypatch.setattr(precision_module, "_cpu_flags", lambda: {"amx_bf16": True})
    assert bf16_unsupported(CPU) is None


@needs_bf16
def test_a_loaded_bf16_model_is_refused_where_the_hardware_lacks_it(small_point_dataset, tmp_path, monkeypatch) -> None:
    small_model(small_point_dataset, precision="bf16").save(tmp_path / "model.zip")
    model = NFHIQL.load(tmp_path / "model.zip", dataset=small_point_dataset)
    assert model.precision == "bf16"
    monkeypatch.setattr(precision_module, "_cpu_flags", lambda: {})
    with pytest.raises(ValueError, match="precision: expected a device with bfloat16 hardware"):
        model.learn(1)
    assert model.num_timesteps == 0


@needs_bf16
@pytest.mark.parametrize("cls", [NFHIQL, HIQL])
def test_bf16_matmuls_in_bfloat16_and_densities_in_float32(small_point_dataset, cls) -> None:
    """In the forward pass only the networks' layers run in bfloat16 (matmuls, their activations, the casts);
    every sum (log-determinants, log-probabilities, the losses' means) and every loss is float32. The step leaves
    every parameter float32."""
    model = small_model(small_point_dataset, cls, precision="bf16")
    batch = model.sampler.sample(model.batch_size)
    with training_autocast("bf16", CPU), OpDtypes() as ops:
        loss, info = model.compute_losses(batch)
    in_bf16 = {name for name, dtype in ops.seen if dtype == th.bfloat16}
    assert {"aten.addmm.default", "aten.gelu.default"} <= in_bf16
    assert in_bf16 <= {"aten.addmm.default", "aten.mm.default", "aten.gelu.default", "aten._to_copy.default",
                       "aten.t.default", "aten.view.default", "aten.split.Tensor"}, in_bf16
    matmuls = [dtype for name, dtype in ops.seen if name in MATMULS]
    # Hidden layers in bfloat16; each network's output layer (OutputLinear, the ensemble's last) in float32.
    assert matmuls.count(th.bfloat16) > matmuls.count(th.float32) > 0
    sums = {dtype for name, dtype in ops.seen if name.startswith(("aten.sum", "aten.mean"))}
    assert sums == {th.float32}
    assert loss.dtype == th.float32 and all(v.dtype == th.float32 for v in info.values())
    model.train_step()
    assert all(p.dtype == th.float32 for p in model.policy.parameters())


@needs_bf16
def test_bf16_step_close_to_the_fp32_step(small_point_dataset) -> None:
    """Same seed, same batch: the bf16 losses are the fp32 ones to bfloat16's ~3 significant digits."""
    fp32 = small_model(small_point_dataset, precision="fp32").train_step()
    bf16 = small_model(small_point_dataset, precision="bf16").train_step()
    for key in ("value/value_loss", "high_actor/actor_loss", "low_actor/actor_loss"):
        assert bf16[key] != fp32[key]
        assert float(bf16[key]) == pytest.approx(float(fp32[key]), rel=0.05, abs=0.05), key


@needs_bf16
@pytest.mark.parametrize("cls, policy_kwargs", [
    (GCIQL, dict(value_hidden=(16, 16), actor_kwargs=dict(hidden=(16, 16)))),
    (GCBC, dict(actor_head="flow", actor_kwargs=dict(n_couplings=2, hidden=(16, 16)))),
])
def test_flat_algorithms_train_in_bf16(small_point_dataset, cls, policy_kwargs, tmp_path) -> None:
    model = cls(dataset=small_point_dataset, batch_size=32, precision="bf16", seed=0, policy_kwargs=policy_kwargs)
    model.learn(3)
    model.save(tmp_path / "m.zip")
    assert cls.load(tmp_path / "m.zip").precision == "bf16"


@needs_bf16
def test_lu_mixing_stays_float32_under_bf16(small_point_dataset) -> None:
    flow = dict(n_couplings=2, hidden=(16, 16), permutation="lu")
    model = small_model(small_point_dataset, precision="bf16",
                        policy_kwargs=dict(high_actor_kwargs=flow, low_actor_kwargs=flow))
    with training_autocast("bf16", CPU), OpDtypes() as ops:
        model.compute_losses(model.sampler.sample(model.batch_size))
    # The [dim, dim] factor product and the mixing itself: float32 matmuls among the bfloat16 ones.
    matmul_dtypes = [dtype for name, dtype in ops.seen if name in MATMULS]
    assert th.float32 in matmul_dtypes and th.bfloat16 in matmul_dtypes


def test_fp32_runs_no_bfloat16_op(small_point_dataset) -> None:
    model = small_model(small_point_dataset)
    assert model.precision == "fp32"
    with OpDtypes() as ops:
        model.train_step()
    assert th.bfloat16 not in {dtype for _, dtype in ops.seen}


ENV = "pointmaze-medium-navigate-v0"
TINY = ("policy_kwargs:dict(value_hidden=(16, 16), high_actor_kwargs=dict(n_couplings=2, hidden=(16, 16)), "
        "low_actor_kwargs=dict(n_couplings=2, hidden=(16, 16)))")


def _train(tmp_path, monkeypatch, *flags: str) -> int:
    from sb3_nfhiql.cli import main

    monkeypatch.setenv("SB3_NFHIQL_DATA_DIR", str(tmp_path / "data"))
    return main(["train", "--env", ENV, "-n", "2", "--dataset-episodes", "2", "--eval-freq", "0", "--no-final-eval",
                 "-f", str(tmp_path / "logs"), "--threads", "1", "--no-progress", "-v", "0", *flags,
                 "-params", "batch_size:8", "compile_losses:False", TINY])


@needs_bf16
def test_cli_precision_flag_trains_and_records_bf16(tmp_path, monkeypatch) -> None:
    import yaml

    assert _train(tmp_path, monkeypatch, "--precision", "bf16") == 0
    run = tmp_path / "logs" / "nfhiql" / f"{ENV}_1"
    assert yaml.safe_load((run / ENV / "config.yml").read_text())["precision"] == "bf16"
    assert NFHIQL.load(run / f"{ENV}.zip").precision == "bf16"


def test_cli_precision_flag_against_params_is_one_line(tmp_path, monkeypatch, capsys) -> None:
    from sb3_nfhiql.cli import main

    monkeypatch.setenv("SB3_NFHIQL_DATA_DIR", str(tmp_path / "data"))
    code = main(["train", "--env", ENV, "-n", "2", "-f", str(tmp_path / "logs"), "--precision", "fp32",
                 "-params", "precision:'bf16'"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert "--precision: expected the value of -params precision ('bf16') or one of the two, found 'fp32'" in err
    assert not (tmp_path / "logs").exists() and not (tmp_path / "data").exists()
    with pytest.raises(SystemExit):  # argparse's own choices check
        main(["train", "--precision", "fp16"])


@needs_bf16
def test_bf16_outputs_are_not_rounded_to_bfloat16(small_point_dataset) -> None:
    """A value near -50 has a bfloat16 step of 0.25, coarser than the advantages the actors are weighted by: the
    output layers run in float32, so the values (and the flows' log-scales) carry float32 resolution."""
    model = small_model(small_point_dataset, precision="bf16").learn(20)  # the couplings' last layers start at 0
    policy = model.policy
    s = th.as_tensor(small_point_dataset.observations[:256])
    g = th.as_tensor(small_point_dataset.observations[100:356])
    with th.no_grad(), training_autocast("bf16", CPU):
        v = policy.values(s, policy.goal_rep(s, g)) * 1000.0 - 50.0  # scaled so that rounding would show
        raw = policy.values(s, policy.goal_rep(s, g))
        context = policy.low_context(s, policy.goal_rep(s, g))
        shift, log_scale = policy.low_actor.transforms[0].shift_and_log_scale(s[:, :1], context)
    for x in (raw, shift, log_scale, v):
        assert x.dtype == th.float32
    for x in (raw, log_scale + 1.0):
        assert (x != x.to(th.bfloat16).float()).any(), "values quantised to bfloat16"
