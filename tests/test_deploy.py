"""The NumPy export's format and features beyond the per-algorithm contract: flow features (LU mixing, random
permutations, context encoders, squashing, layer norm), raw-state subgoals, format-1 files, the NumPy pass of
deterministic predict following weight edits, and large batches staying with PyTorch.

That every registered algorithm and head exports PyTorch's deterministic actions (to a file, in memory, and
with torch missing) is tests/test_contract.py's."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from sb3_nfhiql import GCBC, HIQL, NFHIQL
from sb3_nfhiql.deploy import NumpyPolicy, export_numpy

from conftest import goal_obs, perturbed

FLOW = dict(n_couplings=3, hidden=(32, 32))

# Export features the contract's default configurations do not reach.
CASES = {
    "flow-lu-encoder-squash": (NFHIQL, dict(
        value_hidden=(32,), high_actor_kwargs=dict(FLOW, permutation="lu", context_encoder=(16,), context_features=8),
        low_actor_kwargs=dict(FLOW, permutation="random", layer_norm=True, squash=True))),
    "state-subgoals": (NFHIQL, dict(value_hidden=(32,), high_actor_kwargs=FLOW, low_actor_kwargs=FLOW,
                                    normalize_observations=True)),
    "gaussian-layer-norm": (GCBC, dict(actor_kwargs=dict(hidden=(32,), layer_norm=True))),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_numpy_policy_matches_torch(case, small_point_dataset, tmp_path) -> None:
    cls, policy_kwargs = CASES[case]
    extra = dict(subgoal_space="state") if case == "state-subgoals" else {}
    if cls is NFHIQL:
        policy_kwargs = dict(policy_kwargs, subgoal_update_interval=2)
    model = perturbed(cls(dataset=small_point_dataset, seed=0, policy_kwargs=policy_kwargs, **extra))
    model.policy.numpy_predict = False  # the reference: PyTorch's forward pass
    path = export_numpy(model, tmp_path / "policy")
    policy = NumpyPolicy(path)
    torch_state = numpy_state = None
    for t in range(5):
        obs = goal_obs(small_point_dataset, np.arange(4) + 10 * t, np.arange(50, 54))
        start = np.array([t == 0, t == 0, t == 3, False])
        expected, torch_state = model.predict(obs, torch_state, start, deterministic=True)
        actions, numpy_state = policy.predict(obs, numpy_state, start)
        np.testing.assert_allclose(actions, expected, atol=2e-5, rtol=1e-4)
        if torch_state is not None:
            for a, b in zip(torch_state, numpy_state):
                np.testing.assert_allclose(a, b, atol=2e-5, rtol=1e-4)
    one, _ = policy.predict({k: v[0] for k, v in goal_obs(small_point_dataset, [0], [9]).items()})
    assert one.shape == (2,)


# ---- the same NumPy pass inside the PyTorch policies' deterministic CPU predict -------------------------------
def _predict_both(model, obs, state=None, start=None):
    model.policy.numpy_predict = False
    expected = model.predict(obs, state, start, deterministic=True)
    model.policy.numpy_predict = True
    return expected, model.predict(obs, state, start, deterministic=True)


@pytest.mark.parametrize("case", sorted(CASES))
def test_deterministic_predict_runs_numpy_and_matches_torch(case, small_point_dataset) -> None:
    cls, policy_kwargs = CASES[case]
    extra = dict(subgoal_space="state") if case == "state-subgoals" else {}
    model = perturbed(cls(dataset=small_point_dataset, batch_size=32, seed=0, policy_kwargs=policy_kwargs, **extra))
    obs = goal_obs(small_point_dataset, np.arange(3), np.arange(50, 53))
    (expected, _), (actions, _) = _predict_both(model, obs)
    np.testing.assert_allclose(actions, expected, atol=2e-5, rtol=1e-4)
    assert model.policy._numpy_policy(True) is not None, "the NumPy pass must be in use"
    assert model.policy._numpy_policy(False) is None, "stochastic actions stay with PyTorch"
    # Training changes the weights in place (fused Adam, LU factors): the next predict must see the new ones.
    model.learn(3)
    (expected_after, _), (actions_after, _) = _predict_both(model, obs)
    assert not np.allclose(actions_after, actions)
    np.testing.assert_allclose(actions_after, expected_after, atol=2e-5, rtol=1e-4)


def test_numpy_predict_follows_loaded_and_edited_weights(small_point_dataset, tmp_path) -> None:
    import copy
    import pickle

    model = perturbed(NFHIQL(dataset=small_point_dataset, seed=0, policy_kwargs=CASES["flow-lu-encoder-squash"][1]))
    obs = goal_obs(small_point_dataset, np.arange(2), np.arange(40, 42))
    before, _ = model.predict(obs, deterministic=True)
    other = perturbed(NFHIQL(dataset=small_point_dataset, seed=5, policy_kwargs=CASES["flow-lu-encoder-squash"][1]))
    model.set_parameters(other.get_parameters())
    (expected, _), (loaded, _) = _predict_both(model, obs)
    assert not np.allclose(loaded, before)
    np.testing.assert_allclose(loaded, expected, atol=2e-5, rtol=1e-4)
    # A copy predicts on its own weights, not on views of the original's.
    clone = copy.deepcopy(model.policy)
    pickle.loads(pickle.dumps(model.policy))
    with th.no_grad():
        for p in model.policy.parameters():
            p.mul_(0.5)
    model.policy.set_training_mode(True)  # what learn() does before it changes weights
    np.testing.assert_allclose(clone.predict(obs, deterministic=True)[0], loaded, atol=1e-6)
    (expected, _), (halved, _) = _predict_both(model, obs)
    np.testing.assert_allclose(halved, expected, atol=2e-5, rtol=1e-4)
    # An in-place edit with no change of mode (a hand-written optimiser loop): views follow it, and the LU
    # inverses, computed from the factors, are redone because the factors' versions moved.
    from sb3_nfhiql.common.nn.flows import LULinear

    with th.no_grad():
        for m in model.policy.modules():
            if isinstance(m, LULinear):
                m.lower.add_(0.2)
                m.log_diag.add_(0.3)
    (expected, _), (edited, _) = _predict_both(model, obs)
    assert not np.allclose(edited, halved)
    np.testing.assert_allclose(edited, expected, atol=2e-5, rtol=1e-4)


def test_reads_format_1_files(small_point_dataset, tmp_path) -> None:
    """0.2.0 wrote LU mixing as ``M`` and ``P^-1`` apart; such files still give the same actions."""
    import json

    from sb3_nfhiql.common.nn.flows import LULinear

    model = perturbed(NFHIQL(dataset=small_point_dataset, seed=0, policy_kwargs=CASES["flow-lu-encoder-squash"][1]))
    path = export_numpy(model, tmp_path / "v2.npz")
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    spec = json.loads(arrays.pop("__spec__").tobytes().decode())
    lus = [(f"high.t{k}", t) for k, t in enumerate(model.policy.high_actor.transforms) if isinstance(t, LULinear)]
    assert lus
    for name, t in lus:
        inverse_order = t.inverse_order.numpy()
        arrays[name + ".m"] = arrays[name + ".m"][inverse_order]  # M[P] -> M
        arrays[name + ".order"] = inverse_order
    spec["version"] = 1
    arrays["__spec__"] = np.frombuffer(json.dumps(spec).encode(), dtype=np.uint8)
    np.savez(tmp_path / "v1.npz", **arrays)
    obs = goal_obs(small_point_dataset, np.arange(3), np.arange(50, 53))
    np.testing.assert_allclose(
        NumpyPolicy(tmp_path / "v1.npz").predict(obs)[0], NumpyPolicy(path).predict(obs)[0], atol=1e-6
    )


def test_large_batches_stay_with_torch(small_point_dataset) -> None:
    from sb3_nfhiql.common.policies import NUMPY_PREDICT_MAX_WORK

    model = HIQL(dataset=small_point_dataset, seed=0, policy_kwargs=dict(value_hidden=(32,)))  # 3x512 actors
    policy = model.policy
    assert policy._numpy_policy(True, rows=1) is not None
    assert policy._numpy_policy(True, rows=1).largest_layer == 512 * 512 <= NUMPY_PREDICT_MAX_WORK
    assert policy._numpy_policy(True, rows=2) is None, "OpenBLAS would thread this product"
    obs = goal_obs(small_point_dataset, np.arange(8), np.arange(50, 58))
    (expected, _), (actions, _) = _predict_both(model, obs)
    np.testing.assert_array_equal(actions, expected)
