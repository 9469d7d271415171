"""NF-GCBC beyond the algorithm contract (tests/test_contract.py: training, save/load, predict, export, resume, bad
input): the paper's flow settings, the Tweedie step of stochastic predictions, and a policy that keeps the modes
of its data where a Gaussian averages them."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from sb3_nfhiql import NFGCBC, ConditionalRealNVP, DiagGaussianHead, GoalDataset
from sb3_nfhiql.common.nn.flows import AffineCoupling, LULinear
from sb3_nfhiql.nfgcbc import NFGCBC_ACTOR_KWARGS


def test_defaults_are_the_reference_flow(small_point_dataset) -> None:
    model = NFGCBC(dataset=small_point_dataset, seed=0, device="cpu")
    actor = model.policy.actor
    assert isinstance(actor, ConditionalRealNVP)
    couplings = [t for t in actor.transforms if isinstance(t, AffineCoupling)]
    assert len(couplings) == 6 and sum(isinstance(t, LULinear) for t in actor.transforms) == 5
    assert all(any(isinstance(m, th.nn.LayerNorm) for m in c.net) for c in couplings)
    encoder = [m for m in actor.context_encoder if isinstance(m, th.nn.Linear)]
    assert [m.out_features for m in encoder] == [512, 512, 512, 512, 64]
    assert (actor.noise_std, actor.denoise) == (0.1, True)
    assert model.batch_size == 256 and model.sampling.actor_geom_sample and model.discount == 0.99


def test_actor_kwargs_are_laid_over_the_reference(small_point_dataset) -> None:
    model = NFGCBC(dataset=small_point_dataset, seed=0, device="cpu",
                   policy_kwargs=dict(actor_kwargs=dict(hidden=(16, 16), n_couplings=2, context_encoder=(8,))))
    kwargs = model.policy.actor_kwargs
    assert kwargs == {**NFGCBC_ACTOR_KWARGS, "hidden": (16, 16), "n_couplings": 2, "context_encoder": (8,)}
    assert model.policy.actor.permutation == "lu" and model.policy.actor.noise_std == 0.1


def test_actor_head_is_refused_naming_it(small_point_dataset) -> None:
    with pytest.raises((TypeError, ValueError), match="actor_head"):
        NFGCBC(dataset=small_point_dataset, device="cpu", policy_kwargs=dict(actor_head="gaussian"))


def test_denoise_must_be_a_bool() -> None:
    with pytest.raises(ValueError, match="denoise: expected True or False, found 'yes'"):
        ConditionalRealNVP(2, 3, denoise="yes")


def test_tweedie_step_of_a_gaussian_is_exact() -> None:
    """For ``N(m, s^2)`` the score is ``-(x - m) / s^2``: the step is ``x - sigma^2 (x - m) / s^2``."""
    th.manual_seed(0)
    head = DiagGaussianHead(3, 4, hidden=(8,), fixed_std=0.5, noise_std=0.2, denoise=True).eval()
    with th.no_grad():
        head.mean_layer.bias.copy_(th.tensor([0.3, -0.2, 0.1]))
    context, x = th.randn(5, 4), th.randn(5, 3)
    mean = head.mean_and_log_std(context)[0]
    expected = x - 0.2**2 * (x - mean) / 0.5**2
    th.testing.assert_close(head.denoised(x, context), expected, rtol=1e-6, atol=1e-6)


def test_tweedie_step_of_a_fresh_flow_shrinks_towards_zero() -> None:
    """A fresh flow is the standard normal (couplings start at the identity, LU at a permutation): score ``-x``."""
    flow = ConditionalRealNVP(3, 2, n_couplings=3, permutation="lu", noise_std=0.1, denoise=True).eval()
    x = th.randn(6, 3)
    th.testing.assert_close(flow.denoised(x, th.randn(6, 2)), (1 - 0.1**2) * x, rtol=1e-5, atol=1e-6)


def test_stochastic_predict_is_the_denoised_sample(small_point_dataset) -> None:
    model = NFGCBC(dataset=small_point_dataset, seed=0, device="cpu",
                   policy_kwargs=dict(actor_kwargs=dict(hidden=(16, 16), n_couplings=2, context_encoder=(16,))))
    model.learn(20)
    policy = model.policy
    obs = {"observation": small_point_dataset.observations[:8], "desired_goal": small_point_dataset.observations[50:58]}
    th.manual_seed(3)
    actions = policy.predict(obs, deterministic=False)[0]
    with th.no_grad():
        context = policy.actor_context(policy.scale_obs(th.as_tensor(obs["observation"])),
                                       policy.scale_goal(th.as_tensor(obs["desired_goal"])))
        th.manual_seed(3)
        sample = policy.actor.sample(context, policy.temperature)
    expected = policy.clip_actions(policy.actor.denoised(sample, context)).numpy()
    np.testing.assert_allclose(actions, expected, rtol=1e-6, atol=1e-6)
    assert not np.allclose(actions, policy.clip_actions(sample).numpy())  # the step moved the samples
    policy.actor.denoise = False
    th.manual_seed(3)
    np.testing.assert_allclose(policy.predict(obs, deterministic=False)[0], policy.clip_actions(sample).numpy(),
                               rtol=1e-6, atol=1e-6)


def _two_mode_dataset(n: int = 4000, seed: int = 0) -> GoalDataset:
    """Every state is followed by action (+0.7, 0) or (-0.7, 0) with equal odds: a mean of 0 was never taken."""
    rng = np.random.default_rng(seed)
    obs = rng.uniform(0, 1, (n, 2)).astype(np.float32)
    actions = np.stack([0.7 * rng.choice([-1.0, 1.0], n), np.zeros(n)], 1).astype(np.float32)
    actions += 0.02 * rng.standard_normal(actions.shape).astype(np.float32)
    terminals = np.zeros(n, bool)
    terminals[99::100] = True
    return GoalDataset(obs, actions, obs, terminals, name="two-modes")


def test_the_flow_keeps_both_modes_where_a_gaussian_cannot() -> None:
    """Held out, the flow's likelihood beats the best any Gaussian policy can reach (the maximum-likelihood fit of
    the data's mean and covariance), and its samples sit at the two modes in equal shares. Without target noise:
    blurred targets delay the split into two modes (600 steps without noise, more than 900 with 0.05)."""
    th.set_num_threads(1)
    data, held_out = _two_mode_dataset(), _two_mode_dataset(seed=1)
    flow = NFGCBC(dataset=data, seed=0, device="cpu", batch_size=256, learning_rate=1e-3, compile_losses=False,
                  policy_kwargs=dict(actor_kwargs=dict(hidden=(64, 64), n_couplings=4, context_encoder=(32,),
                                                       context_features=16, noise_std=0.0)))
    flow.learn(900)
    policy = flow.policy
    policy.set_training_mode(False)
    obs, goals = th.as_tensor(held_out.observations[:1000]), th.as_tensor(held_out.observations[1:1001])
    with th.no_grad():
        context = policy.actor_context(policy.scale_obs(obs), policy.scale_goal(goals))
        nll = float(-policy.actor.log_prob(th.as_tensor(held_out.actions[:1000]), context).mean())
        th.manual_seed(0)
        a = policy.actor.sample(context)[:, 0].numpy()
    cov = np.cov(held_out.actions.astype(np.float64).T)
    best_gaussian_nll = 0.5 * np.log(np.linalg.det(2 * np.pi * np.e * cov))
    assert nll < best_gaussian_nll - 0.8, (nll, best_gaussian_nll)
    near_a_mode = np.abs(np.abs(a) - 0.7) < 0.2
    assert near_a_mode.mean() > 0.6, f"only {near_a_mode.mean():.2f} of the flow's actions near +-0.7"
    assert 0.35 < (a > 0).mean() < 0.65, f"{(a > 0).mean():.2f} of the flow's actions on the + side"
