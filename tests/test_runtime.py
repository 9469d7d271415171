"""The NumPy runtime and the exports it runs: every layer's export against its torch forward, the policies'
specs (and the subclasses that must not get one), the torch-free import, and files that are not exports."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from typing import Any

import numpy as np
import pytest
import torch as th
from torch import nn

from sb3_nfhiql import GCBC, NFHIQL
from sb3_nfhiql.common.export.runtime import NumpyPolicy, SpecRunner, _normal_cdf
from sb3_nfhiql.common.nn.flows import AffineCoupling, ConditionalRealNVP, LULinear, Permutation, TanhSquash
from sb3_nfhiql.common.nn.heads import ConditionalHead, DiagGaussianHead
from sb3_nfhiql.common.nn.networks import EnsembleMLP, export_mlp, mlp
from sb3_nfhiql.deploy import FORMAT_VERSION, export_numpy
from sb3_nfhiql.gcbc.policies import GCBCPolicy
from sb3_nfhiql.nfhiql.policies import NFHIQLPolicy

from conftest import goal_obs, perturbed

ATOL = 2e-5
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = dict(n_couplings=2, hidden=(16,))


def rand(*shape: int, seed: int = 1) -> np.ndarray:
    return np.random.default_rng(seed).standard_normal(shape).astype(np.float32)


def exported(module: Any, copy: bool = True) -> tuple[Any, dict[str, np.ndarray]]:
    arrays: dict[str, np.ndarray] = {}
    spec = module.export("m", arrays, copy) if hasattr(module, "export") else export_mlp(module, "m", arrays, copy)
    assert spec is not None
    json.dumps(spec)  # JSON-able
    return spec, arrays


# ---- 1. every layer: the runtime op on its exported spec is its torch forward -------------------------------
@pytest.mark.parametrize("bound, layer_norm", [(2.0, False), (None, True)])
def test_coupling(bound, layer_norm) -> None:
    t = perturbed(AffineCoupling(5, 3, (16, 16), nn.GELU, layer_norm, bound), scale=0.1)
    spec, arrays = exported(t)
    u, features = rand(7, 5), rand(7, 3, seed=2)
    expected = t(th.as_tensor(u), th.as_tensor(features))[0].detach().numpy()
    np.testing.assert_allclose(SpecRunner(arrays).run_transform(spec, u, features), expected, atol=ATOL)


@pytest.mark.parametrize("permutation", ["random", "reverse"])
def test_permutation(permutation) -> None:
    t = ConditionalRealNVP._mixing(6, permutation, th.Generator().manual_seed(3))
    assert isinstance(t, Permutation)
    spec, arrays = exported(t)
    runner = SpecRunner(arrays)
    assert (runner._transform(spec)[0] == "reverse") == (permutation == "reverse"), "the reversal runs as a view"
    u = rand(4, 6)
    np.testing.assert_array_equal(runner.run_transform(spec, u, u[:, :0]), t(th.as_tensor(u), None)[0].numpy())


def test_lu() -> None:
    t = perturbed(LULinear(5, th.arange(4, -1, -1)), scale=0.2)
    spec, arrays = exported(t, copy=False)
    assert not np.shares_memory(arrays["m.m"], t.lower.detach().numpy()), "the LU matrix is a derived copy"
    u = rand(6, 5)
    expected = t(th.as_tensor(u), None)[0].detach().numpy()
    np.testing.assert_allclose(SpecRunner(arrays).run_transform(spec, u, u[:, :0]), expected, atol=ATOL)


def test_tanh_squash() -> None:
    t = TanhSquash()
    spec, arrays = exported(t)
    u = 3 * rand(5, 4)
    expected = t(th.as_tensor(u), None)[0].numpy()
    np.testing.assert_allclose(SpecRunner(arrays).run_transform(spec, u, u[:, :0]), expected, atol=ATOL)


def test_gaussian_head() -> None:
    head = perturbed(DiagGaussianHead(3, 6, hidden=(16, 16), layer_norm=True), scale=0.3)
    spec, arrays = exported(head)
    assert spec["strategy"] == "zero"
    context = rand(5, 6)
    expected = head.deterministic(th.as_tensor(context)).detach().numpy()
    np.testing.assert_allclose(SpecRunner(arrays).run_head(spec, context), expected, atol=ATOL)


@pytest.mark.parametrize("permutation", ["reverse", "random", "lu"])
def test_flow_head(permutation) -> None:
    head = perturbed(ConditionalRealNVP(
        4, 6, n_couplings=3, hidden=(16,), permutation=permutation, context_encoder=(8,), context_features=5,
        layer_norm=True, squash=True,
    ), scale=0.2)
    spec, arrays = exported(head)
    context = rand(5, 6)
    expected = head.deterministic(th.as_tensor(context)).detach().numpy()
    np.testing.assert_allclose(SpecRunner(arrays).run_head(spec, context), expected, atol=ATOL)


@pytest.mark.parametrize("permutation, squash", [("reverse", False), ("random", True), ("lu", False), ("lu", True)])
def test_flow_head_mode(permutation, squash) -> None:
    """The "mode" strategy: the runtime picks the same fixed base point as PyTorch (log-densities, tanh included)."""
    head = perturbed(ConditionalRealNVP(
        3, 6, n_couplings=3, hidden=(16,), permutation=permutation, squash=squash, deterministic_strategy="mode",
        n_samples=12, best_of_n_temperature=0.8,
    ), scale=0.3)
    spec, arrays = exported(head)
    assert spec["strategy"] == "mode" and arrays[spec["points"]].shape == (12, 3)
    context = rand(7, 6)
    expected = head.deterministic(th.as_tensor(context)).detach().numpy()
    np.testing.assert_allclose(SpecRunner(arrays).run_head(spec, context), expected, atol=ATOL)


def test_mode_strategy_seeks_the_density_peak() -> None:
    head = perturbed(ConditionalRealNVP(2, 4, n_couplings=3, hidden=(16,), deterministic_strategy="mode",
                                        n_samples=32), scale=0.4)
    context = th.as_tensor(rand(9, 4))
    with th.no_grad():
        mode = head.deterministic(context)
        zero = head.deterministic(context, "zero")
        points = head.mode_points(32, 1.0)
        assert th.equal(points[0], th.zeros(2)) and th.equal(points, head.mode_points(32, 1.0))
        # the chosen output has the highest log-density of all candidates, and never a lower one than u = 0
        candidates = [head.push(u.expand(9, 2), context) for u in points]
        best = th.stack([log_p for _, log_p in candidates]).amax(0)
        th.testing.assert_close(head.log_prob(mode, context), best, atol=1e-4, rtol=1e-4)
        assert (head.log_prob(mode, context) >= head.log_prob(zero, context) - 1e-4).all()
        assert th.equal(head.deterministic(context), mode), "the same observation gives the same action"
        th.testing.assert_close(head.deterministic(context[:3]), mode[:3])  # rows do not interact
    gaussian = DiagGaussianHead(2, 4, hidden=(8,), deterministic_strategy="mode")
    assert th.equal(gaussian.deterministic(context), gaussian.deterministic(context, "zero"))
    assert exported(gaussian)[0]["strategy"] == "zero"


@pytest.mark.parametrize("layer_norm, out_dim", [(False, 3), (True, 3), (True, None)])
def test_mlp(layer_norm, out_dim) -> None:
    seq = perturbed(mlp(5, (16, 8), out_dim, layer_norm=layer_norm), scale=0.3)
    spec, arrays = exported(seq)
    x = rand(7, 5)
    np.testing.assert_allclose(SpecRunner(arrays).run_layers(spec, x), seq(th.as_tensor(x)).detach().numpy(), atol=ATOL)


def test_mlp_views_and_copies() -> None:
    seq = mlp(4, (8,), 2, layer_norm=True)
    _, views = exported(seq, copy=False)
    _, copies = exported(seq, copy=True)
    weight = seq[0].weight
    assert np.shares_memory(views["m.0.w"], weight.detach().numpy()) and views["m.0.w"].shape == (4, 8)
    assert not any(np.shares_memory(copies[k], views[k]) for k in copies)
    x = rand(3, 4)
    with th.no_grad():
        weight.mul_(2.0)
        seq[2].bias.add_(1.0)  # the LayerNorm
    np.testing.assert_allclose(SpecRunner(views).run_layers(exported(seq)[0], x), seq(th.as_tensor(x)).detach().numpy(),
                               atol=ATOL, err_msg="views follow in-place updates")


@pytest.mark.parametrize("module", [nn.Sequential(nn.Linear(3, 4), nn.ReLU()), nn.GELU(approximate="tanh"),
                                    nn.Linear(3, 4, bias=False), nn.Sequential(nn.Linear(3, 4), nn.Dropout())])
def test_mlp_without_numpy_pass(module) -> None:
    arrays: dict[str, np.ndarray] = {}
    assert export_mlp(module, "m", arrays, True) is None
    assert not arrays, "nothing is written for a network without a NumPy pass"


@pytest.mark.parametrize("layer_norm", [True, False])
def test_ensemble(layer_norm) -> None:
    ens = perturbed(EnsembleMLP(2, 5, (16, 8), 3, layer_norm=layer_norm), scale=0.1)
    spec, arrays = exported(ens)
    runner = SpecRunner(arrays)
    shared, stacked = rand(6, 5), rand(2, 6, 5, seed=4)
    for x in (shared, stacked):
        expected = ens(th.as_tensor(x)).detach().numpy()
        np.testing.assert_allclose(runner.run_ensemble(spec, x), expected, atol=ATOL)


def test_heads_with_another_strategy_have_no_spec() -> None:
    for head in (DiagGaussianHead(2, 3, hidden=(8,), deterministic_strategy="best_of_n"),
                 ConditionalRealNVP(2, 3, deterministic_strategy="best_of_n", **TINY),
                 ConditionalRealNVP(2, 3, deterministic_strategy="temperature", **TINY)):
        arrays: dict[str, np.ndarray] = {}
        assert head.export("h", arrays, True) is None
        assert not arrays


def test_abstract_head_and_overridden_layers_have_no_spec() -> None:
    class Shifted(AffineCoupling):
        def forward(self, u, features):
            x, log_det = super().forward(u, features)
            return x + 1, log_det

    class OwnZero(DiagGaussianHead):
        def _zero(self, context):
            return super()._zero(context) * 2

    assert ConditionalHead.export(DiagGaussianHead(2, 3, hidden=(8,)), "h", {}, True) is None
    assert Shifted(4, 2, (8,), nn.GELU, False, 2.0).export("t", {}, True) is None
    assert OwnZero(2, 3, hidden=(8,)).export("h", {}, True) is None


def test_a_spec_with_a_strategy_the_runtime_lacks_is_refused() -> None:
    head = DiagGaussianHead(2, 3, hidden=(8,))
    spec, arrays = exported(head)
    with pytest.raises(ValueError, match="best_of_n"):
        SpecRunner(arrays).run_head(dict(spec, strategy="best_of_n"), rand(2, 3))


# ---- 2. no torch ------------------------------------------------------------------------------------------
def test_runtime_imports_without_torch() -> None:
    x = np.linspace(-6, 6, 101, dtype=np.float32)
    script = textwrap.dedent("""
        import sys
        for name in ("torch", "scipy", "scipy.special", "gymnasium", "stable_baselines3"):
            sys.modules[name] = None
        import numpy as np
        import sb3_nfhiql.common.export.runtime as runtime
        from sb3_nfhiql.deploy import NumpyPolicy
        import sb3_nfhiql.common.runtime as before_0_9  # the module's name until 0.9.0: the same module
        assert NumpyPolicy is runtime.NumpyPolicy and before_0_9 is runtime
        assert not [m for m, v in sys.modules.items() if m.split(".")[0] == "torch" and v is not None]
        x = np.linspace(-6, 6, 101, dtype=np.float32)
        print(repr(runtime._normal_cdf(x).tolist()))  # the Abramowitz-Stegun fallback: no SciPy here
    """)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [ROOT, os.environ.get("PYTHONPATH")])))
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    np.testing.assert_allclose(np.array(eval(out.stdout)), _normal_cdf(x), atol=3e-7)


def test_export_and_runtime_modules_import_nothing_above_common() -> None:
    """The bottom layer exports and runs specs without the public API (``deploy.py``) above it."""
    import ast
    import pathlib

    common = pathlib.Path(ROOT) / "sb3_nfhiql" / "common"
    for name in ("export/runtime", "export/hierarchy", "nn/networks", "nn/heads", "nn/flows", "policies"):
        path = common / f"{name}.py"
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0 else [])
            for name in names:
                assert not name.startswith("sb3_nfhiql.") or name.startswith("sb3_nfhiql.common"), (path.name, name)


# ---- 3. the policies' specs -------------------------------------------------------------------------------
class ScaledLowContext(NFHIQLPolicy):
    """A subclass whose low level sees a scaled subgoal: a NumPy pass of NFHIQLPolicy's would be stale."""

    def low_context(self, obs: th.Tensor, subgoal: th.Tensor) -> th.Tensor:
        return th.cat([obs, 0.5 * subgoal], dim=-1)


class SwappedActorContext(GCBCPolicy):
    """A flat actor on ``[g; s]`` instead of ``[s; g]``."""

    def actor_context(self, obs: th.Tensor, goal: th.Tensor) -> th.Tensor:
        return th.cat([goal, obs], dim=-1)


def _torch_action(policy: Any, obs: dict[str, np.ndarray]) -> np.ndarray:
    o, g = th.as_tensor(obs["observation"]), th.as_tensor(obs["desired_goal"])
    if isinstance(policy, NFHIQLPolicy):
        return policy.act(o, policy.propose_subgoal(o, g, True), True).numpy()
    return policy.act(o, g, True).numpy()


@pytest.mark.parametrize("algo, policy_class, kwargs", [
    (NFHIQL, ScaledLowContext, dict(value_hidden=(16,), high_actor_kwargs=TINY, low_actor_kwargs=TINY)),
    (GCBC, SwappedActorContext, dict(actor_kwargs=dict(hidden=(16,)))),
])
def test_a_subclass_that_changes_a_context_predicts_with_torch(algo, policy_class, kwargs, small_point_dataset) -> None:
    model = algo(policy_class, dataset=small_point_dataset, batch_size=32, seed=0, policy_kwargs=kwargs)
    perturbed(model, scale=0.3)
    missing: list[str] = []
    assert model.policy.numpy_spec(missing=missing) is None
    assert "context" in missing[0] and policy_class.__name__ in missing[0]
    assert model.policy._numpy_policy(True) is None
    obs = goal_obs(small_point_dataset, np.arange(3), np.arange(50, 53))
    actions, _ = model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(actions, _torch_action(model.policy, obs))
    # ... which is not what the parent's pass computes: a stale NumPy pass would have been caught here
    parent = algo(dataset=small_point_dataset, batch_size=32, seed=0, policy_kwargs=kwargs)
    parent.policy.load_state_dict(model.policy.state_dict())
    assert not np.allclose(parent.predict(obs, deterministic=True)[0], actions, atol=1e-4)
    with pytest.raises(ValueError, match=f"{policy_class.__name__}.*context"):
        export_numpy(model, "never-written.npz")


def test_best_of_n_heads_predict_with_torch_and_do_not_export(small_point_dataset, tmp_path) -> None:
    low = dict(TINY, deterministic_strategy="best_of_n")
    kwargs = dict(value_hidden=(16,), high_actor_kwargs=TINY, low_actor_kwargs=low)
    model = NFHIQL(dataset=small_point_dataset, batch_size=32, seed=0, policy_kwargs=kwargs)
    missing: list[str] = []
    assert model.policy.numpy_spec(missing=missing) is None
    assert missing == ["low_actor (ConditionalRealNVP, deterministic_strategy='best_of_n')"]
    assert model.policy._numpy_policy(True) is None
    obs = goal_obs(small_point_dataset, np.arange(2), np.arange(50, 52))
    assert model.predict(obs, deterministic=True)[0].shape == (2, 2)
    with pytest.raises(ValueError, match=r"NFHIQLPolicy .*low_actor .*best_of_n"):
        export_numpy(model, tmp_path / "policy.npz")
    assert not list(tmp_path.iterdir()), "no file, not even a temporary one"


@pytest.mark.parametrize("subgoal_space", ["rep", "state"])
def test_hierarchical_spec_states_its_contexts(subgoal_space, small_point_dataset) -> None:
    model = NFHIQL(dataset=small_point_dataset, batch_size=32, seed=0, subgoal_space=subgoal_space,
                   policy_kwargs=dict(value_hidden=(16,), high_actor_kwargs=TINY, low_actor_kwargs=TINY))
    spec, _ = model.policy.numpy_spec()
    assert spec["version"] == FORMAT_VERSION
    assert spec["high_context"] == ["obs", "goal"] and spec["low_context"] == ["obs", "subgoal"]
    assert spec["subgoal"] == ("length_normalize" if subgoal_space == "rep" else None)
    assert spec["high"]["strategy"] == spec["low"]["strategy"] == "zero"


def test_engine_runs_the_policys_own_spec_on_views(small_point_dataset) -> None:
    kwargs = dict(value_hidden=(16,), high_actor_kwargs=dict(TINY, permutation="lu"), low_actor_kwargs=TINY)
    model = NFHIQL(dataset=small_point_dataset, batch_size=32, seed=0, policy_kwargs=kwargs)
    engine = model.policy._numpy_policy(True)
    assert isinstance(engine, NumpyPolicy) and len(engine._sources) == 3  # L, U, log-diag of the one LU
    weight = model.policy.low_actor.transforms[0].net[0].weight
    assert np.shares_memory(engine.arrays["low.t0.0.w"], weight.detach().numpy())
    with th.no_grad():
        model.policy.high_actor.transforms[1].log_diag.add_(0.1)
    assert engine.stale() and model.policy._numpy_policy(True) is not engine


def test_spec_without_contexts_reads_as_format_2(small_point_dataset, tmp_path) -> None:
    """A format-2 file (no contexts, no strategies) runs the contexts the package's policies had then."""
    kwargs = dict(value_hidden=(16,), high_actor_kwargs=TINY, low_actor_kwargs=TINY)
    policy = NFHIQL(dataset=small_point_dataset, batch_size=32, seed=0, policy_kwargs=kwargs).policy
    model = perturbed(policy, scale=0.3)
    path = export_numpy(model, tmp_path / "v3.npz")
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    spec = json.loads(arrays.pop("__spec__").tobytes().decode())
    for key in ("high_context", "low_context", "subgoal"):
        del spec[key]
    for head in ("high", "low"):
        del spec[head]["strategy"]
    spec["version"] = 2
    arrays["__spec__"] = np.frombuffer(json.dumps(spec).encode(), dtype=np.uint8)
    np.savez(tmp_path / "v2.npz", **arrays)
    obs = goal_obs(small_point_dataset, np.arange(3), np.arange(50, 53))
    np.testing.assert_array_equal(NumpyPolicy(tmp_path / "v2.npz").predict(obs)[0], NumpyPolicy(path).predict(obs)[0])
    spec["version"] = 99
    arrays["__spec__"] = np.frombuffer(json.dumps(spec).encode(), dtype=np.uint8)
    np.savez(tmp_path / "v99.npz", **arrays)
    with pytest.raises(ValueError, match="format version"):
        NumpyPolicy(tmp_path / "v99.npz")


# ---- 4. files that are not exports ------------------------------------------------------------------------
def test_loading_what_is_not_an_export_says_so(small_point_dataset, tmp_path) -> None:
    model = GCBC(dataset=small_point_dataset, batch_size=32, seed=0, policy_kwargs=dict(actor_kwargs=dict(hidden=(8,))))
    model.save(tmp_path / "model.zip")
    np.savez(tmp_path / "arrays.npz", x=np.zeros(3))
    np.save(tmp_path / "one.npy", np.zeros(3))
    (tmp_path / "notes.txt").write_text("not numpy\n")
    (tmp_path / "empty.npz").write_bytes(b"")
    for name in ("model.zip", "arrays.npz", "one.npy", "notes.txt", "empty.npz"):
        with pytest.raises(ValueError, match=r"not an exported policy.*export_numpy"):
            NumpyPolicy(tmp_path / name)
    with pytest.raises(FileNotFoundError):
        NumpyPolicy(tmp_path / "missing.npz")


def test_export_numpy_of_something_else_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="not a policy of sb3_nfhiql"):
        export_numpy(nn.Linear(2, 2), "never-written.npz")
