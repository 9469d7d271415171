"""Tests of the conditional density heads: the RealNVP flow and the diagonal Gaussian (issue 3)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy import stats
from torch import nn

from sb3_nfhiql.common.nn.flows import AffineCoupling, ConditionalRealNVP, LULinear, Permutation, TanhSquash
from sb3_nfhiql.common.nn.heads import DiagGaussianHead

torch.set_num_threads(1)
PERMUTATIONS = ["reverse", "random", "lu"]


def perturb(module: nn.Module, scale: float = 0.3, seed: int = 0) -> nn.Module:
    """Move every parameter off its initialisation (the zero last layers make the flow the identity)."""
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.add_(scale * torch.randn(p.shape, generator=generator, dtype=p.dtype))
    return module


def small_flow(dim: int = 3, context_dim: int = 2, **kwargs) -> ConditionalRealNVP:
    kwargs = {"n_couplings": 3, "hidden": (16, 16), **kwargs}
    return perturb(ConditionalRealNVP(dim, context_dim, **kwargs).double())


def std_normal(u: torch.Tensor) -> torch.Tensor:
    return torch.distributions.Normal(0.0, 1.0).log_prob(u).sum(-1)


# --- exactness ------------------------------------------------------------------------------------------------
FLOW_CASES = [
    pytest.param(dict(dim=dim, permutation=perm, context_encoder=enc), id=f"{perm}-d{dim}-enc{len(enc)}")
    for perm in PERMUTATIONS
    for dim in (1, 4)
    for enc in ((), (8,))
] + [
    pytest.param(dict(dim=5, permutation="lu", context_encoder=(8,), context_features=4, layer_norm=True), id="lu-ln"),
    pytest.param(dict(dim=3, permutation="random", squash=True), id="squash"),
]


@pytest.mark.parametrize("case", FLOW_CASES)
def test_log_prob_is_change_of_variables_with_autograd_jacobian(case: dict) -> None:
    torch.manual_seed(1)
    flow = small_flow(**case)
    dim = flow.dim
    context = torch.randn(5, 2, dtype=torch.float64)
    x = torch.randn(5, dim, dtype=torch.float64)
    if flow.squash:
        x = 0.9 * torch.tanh(x)
    log_prob = flow.log_prob(x, context)
    u, inv_log_det = flow.inverse_transform(x, context)
    for i in range(5):
        ci = context[i : i + 1]
        jac = torch.autograd.functional.jacobian(lambda xi: flow.inverse_transform(xi[None], ci)[0][0], x[i])
        log_abs_det = torch.linalg.slogdet(jac).logabsdet
        assert torch.allclose(inv_log_det[i], log_abs_det, atol=1e-6)
        assert torch.allclose(log_prob[i], std_normal(u[i]) + log_abs_det, atol=1e-6)
        fwd_jac = torch.autograd.functional.jacobian(lambda ui: flow.forward_transform(ui[None], ci)[0][0], u[i])
        fwd_log_det = flow.forward_transform(u[i : i + 1], ci)[1][0]
        assert torch.allclose(fwd_log_det, torch.linalg.slogdet(fwd_jac).logabsdet, atol=1e-6)
    # both directions invert each other
    assert torch.allclose(flow.forward_transform(u, context)[0], x, atol=1e-9)
    # Off tanh's saturation (|y| > 19 rounds to 1 in float64), where no inverse can recover u.
    u2 = torch.randn(5, dim, dtype=torch.float64) * (0.2 if flow.squash else 1.0)
    x2, fwd_log_det = flow.forward_transform(u2, context)
    assert not flow.squash or x2.abs().max() < 1 - 1e-6
    u_back, back_log_det = flow.inverse_transform(x2, context)
    assert torch.allclose(u_back, u2, atol=1e-8)
    assert torch.allclose(fwd_log_det, -back_log_det, atol=1e-8)


def test_single_coupling_matches_closed_form_gaussian() -> None:
    """One coupling without hidden layers: x1 ~ N(0, 1), x2 | x1, c ~ N(mu, sigma^2) with mu, log sigma linear."""
    flow = ConditionalRealNVP(2, 1, n_couplings=1, hidden=(), log_scale_bound=2.0).double()
    (layer,) = flow.transforms[0].net
    with torch.no_grad():
        # rows: shift, raw log-scale; columns: x1, c
        layer.weight.copy_(torch.tensor([[0.7, -1.2], [0.4, 0.9]], dtype=torch.float64))
        layer.bias.copy_(torch.tensor([0.3, -0.5], dtype=torch.float64))
    rng = np.random.default_rng(0)
    x = rng.normal(size=(64, 2)) * 1.5
    c = rng.choice([-1.0, 0.5, 2.0], size=(64, 1))
    mu = 0.7 * x[:, 0] - 1.2 * c[:, 0] + 0.3
    log_sigma = 2.0 * np.tanh((0.4 * x[:, 0] + 0.9 * c[:, 0] - 0.5) / 2.0)
    expected = stats.norm.logpdf(x[:, 0]) + stats.norm.logpdf(x[:, 1], loc=mu, scale=np.exp(log_sigma))
    got = flow.log_prob(torch.from_numpy(x), torch.from_numpy(c)).detach().numpy()
    np.testing.assert_allclose(got, expected, atol=1e-10)


def _zuko_transform(flow: ConditionalRealNVP, features: torch.Tensor):
    """The same flow rebuilt from zuko's coupling/permutation/LU transforms, in the sampling direction."""
    zt = pytest.importorskip("zuko").transforms
    from torch.distributions.transforms import AffineTransform, TanhTransform

    parts = []
    for t in flow.transforms:
        if isinstance(t, AffineCoupling):
            def meta(x_a, t=t):
                shift, raw = t.net(torch.cat([x_a, features], -1)).chunk(2, -1)
                b = t.log_scale_bound
                return AffineTransform(shift, torch.exp(b * torch.tanh(raw / b)), event_dim=1)

            parts.append(zt.CouplingTransform(meta, torch.arange(flow.dim) < t.split))
        elif isinstance(t, Permutation):
            parts.append(zt.PermutationTransform(t.order))
        elif isinstance(t, LULinear):
            # ours: u = P L U x, L unit-lower, U upper with diag D; zuko: y = L' U' x, L' lower, U' unit-upper
            d = torch.diag(t.log_diag.exp())
            lower = torch.tril(t.lower, -1) + torch.eye(flow.dim, dtype=d.dtype)
            upper = torch.triu(t.upper, 1) + d
            lu = torch.tril(lower @ d) + torch.triu(torch.linalg.inv(d) @ upper, 1)
            parts += [zt.PermutationTransform(torch.argsort(t.order)), zt.LULinearTransform(lu).inv]
        elif isinstance(t, TanhSquash):
            parts.append(TanhTransform())
    return zt.ComposedTransform(*parts)


@pytest.mark.parametrize("case", [dict(permutation=p) for p in PERMUTATIONS] + [dict(permutation="lu", squash=True)])
def test_log_prob_agrees_with_zuko(case: dict) -> None:
    zuko = pytest.importorskip("zuko")
    torch.manual_seed(2)
    flow = small_flow(dim=5, context_encoder=(8,), **case)
    context = torch.randn(32, 2, dtype=torch.float64)
    with torch.no_grad():
        x = flow.sample(context)
        if flow.squash:
            x = x.clamp(-0.99, 0.99)
        features = flow.context_encoder(context)
        base = zuko.distributions.DiagNormal(torch.zeros(5, dtype=torch.float64), torch.ones(5, dtype=torch.float64))
        reference = zuko.distributions.NormalizingFlow(_zuko_transform(flow, features).inv, base)
        assert torch.allclose(flow.log_prob(x, context), reference.log_prob(x), atol=1e-8)


def test_random_permutations_transform_every_coordinate() -> None:
    """No coordinate may stay in the kept half of two successive couplings (it would never be modelled)."""
    for dim in (2, 5, 8, 29):
        for seed in range(5):
            flow = ConditionalRealNVP(dim, 1, n_couplings=4, permutation="random", seed=seed)
            ids = torch.arange(dim, dtype=torch.float64)[None]
            changed = []
            for t in flow.transforms:
                if isinstance(t, Permutation):
                    ids = t(ids, ids)[0]
                else:
                    changed.append(set(ids[0, t.split :].long().tolist()))
            for a, b in zip(changed, changed[1:]):
                assert a | b == set(range(dim))
            assert len({tuple(t.order.tolist()) for t in flow.transforms if isinstance(t, Permutation)}) > 1 or dim == 2


def test_identity_at_init() -> None:
    for perm in PERMUTATIONS:
        flow = ConditionalRealNVP(4, 3, permutation=perm, context_encoder=(16,))
        x, c = torch.randn(10, 4), torch.randn(10, 3)
        assert torch.allclose(flow.log_prob(x, c), std_normal(x), atol=1e-5)
        assert torch.equal(flow.deterministic(c, "zero"), torch.zeros(10, 4))
        assert float(flow.max_log_scale()) == 0.0


# --- fitting ----------------------------------------------------------------------------------------------------
def _bimodal(n: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """c = +1: modes (+-1.5, 0); c = -1: modes (0, +-1.5); each mode N(., 0.3^2 I)."""
    c = torch.randint(0, 2, (n, 1), generator=generator).float() * 2 - 1
    sign = torch.randint(0, 2, (n, 1), generator=generator).float() * 2 - 1
    mode = torch.where(c > 0, torch.cat([1.5 * sign, 0 * sign], 1), torch.cat([0 * sign, 1.5 * sign], 1))
    return mode + 0.3 * torch.randn(n, 2, generator=generator), c


def test_fits_conditional_bimodal_density_better_than_best_gaussian() -> None:
    torch.manual_seed(0)
    generator = torch.Generator().manual_seed(0)
    x_train, c_train = _bimodal(4096, generator)
    x_test, c_test = _bimodal(2048, generator)
    # the best Gaussian per context (full covariance, fitted on the training data), on held-out data
    gaussian_nll = 0.0
    for value in (-1.0, 1.0):
        train, test = x_train[c_train[:, 0] == value], x_test[c_test[:, 0] == value]
        best = torch.distributions.MultivariateNormal(train.mean(0), torch.cov(train.T))
        gaussian_nll -= best.log_prob(test).sum().item() / len(x_test)
    flow = ConditionalRealNVP(2, 1, n_couplings=4, hidden=(32, 32), log_scale_bound=3.0)
    optimizer = torch.optim.Adam(flow.parameters(), lr=3e-3)
    for _ in range(300):
        idx = torch.randint(0, len(x_train), (256,))
        loss = -flow.log_prob(x_train[idx], c_train[idx]).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        flow_nll = -flow.log_prob(x_test, c_test).mean().item()
    # true NLL ~1.12, best Gaussian ~2.05
    assert flow_nll < gaussian_nll - 0.4, (flow_nll, gaussian_nll)


# --- squash, deterministic strategies, sampling -----------------------------------------------------------------
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_squash_is_finite_at_the_bounds(dtype: torch.dtype) -> None:
    flow = perturb(ConditionalRealNVP(3, 2, hidden=(16,), squash=True)).to(dtype)
    x = torch.tensor([[1.0, -1.0, 0.0], [1.0, 1.0, 1.0], [-1.0, 0.5, -1.0]], dtype=dtype)
    context = torch.randn(3, 2, dtype=dtype)
    log_prob = flow.log_prob(x, context)
    assert torch.isfinite(log_prob).all()
    log_prob.sum().backward()
    assert all(torch.isfinite(p.grad).all() for p in flow.parameters())
    sample = flow.sample(torch.randn(256, 2, dtype=dtype), temperature=3.0)
    assert (sample.abs() <= 1).all()
    assert torch.isfinite(flow.log_prob(sample, torch.randn(256, 2, dtype=dtype))).all()


def test_unsquashed_log_prob_is_not_bounded() -> None:
    flow = small_flow(squash=False)
    x = torch.full((2, 3), 5.0, dtype=torch.float64)
    assert torch.isfinite(flow.log_prob(x, torch.zeros(2, 2, dtype=torch.float64))).all()


@pytest.mark.parametrize("perm", PERMUTATIONS)
def test_deterministic_strategies(perm: str) -> None:
    flow = small_flow(permutation=perm, n_samples=8, best_of_n_temperature=1.0, deterministic_temperature=0.3)
    context = torch.randn(6, 2, dtype=torch.float64)
    zero = flow.forward_transform(torch.zeros(6, 3, dtype=torch.float64), context)[0]
    assert torch.equal(flow.deterministic(context), zero)  # the constructor default is "zero"
    assert torch.equal(flow.deterministic(context, "zero"), zero)
    assert torch.allclose(flow.sample(context, temperature=0.0), zero)

    torch.manual_seed(3)
    best = flow.deterministic(context, "best_of_n")
    torch.manual_seed(3)  # the same candidates: sample j of row b sits at j * B + b
    candidates, candidate_log_p = flow.sample_and_log_prob(context.repeat(8, 1), 1.0)
    candidates, candidate_log_p = candidates.view(8, 6, 3), candidate_log_p.view(8, 6)
    assert best.shape == (6, 3)
    chosen = (candidates - best).abs().amax(-1).argmin(0)
    assert torch.allclose(candidates[chosen, torch.arange(6)], best)
    assert (flow.log_prob(best, context) >= candidate_log_p.amax(0) - 1e-9).all()
    assert torch.allclose(candidate_log_p, flow.log_prob(candidates.view(-1, 3), context.repeat(8, 1)).view(8, 6))

    torch.manual_seed(4)
    tempered = flow.deterministic(context, "temperature")
    torch.manual_seed(4)
    assert torch.equal(tempered, flow.sample(context, 0.3))
    with pytest.raises(ValueError):
        flow.deterministic(context, "argmax")
    with pytest.raises(ValueError):
        ConditionalRealNVP(2, 1, deterministic_strategy="argmax")


def test_best_of_n_is_the_default_when_asked() -> None:
    flow = small_flow(deterministic_strategy="best_of_n", n_samples=4)
    context = torch.randn(3, 2, dtype=torch.float64)
    torch.manual_seed(0)
    a = flow.deterministic(context)
    torch.manual_seed(0)
    assert torch.equal(a, flow.deterministic(context, "best_of_n"))


def test_sample_is_reparameterised_and_log_prob_matches() -> None:
    flow = small_flow(permutation="lu", context_encoder=(8,))
    context = torch.randn(16, 2, dtype=torch.float64)
    x, log_p = flow.sample_and_log_prob(context, temperature=0.7)
    assert x.shape == (16, 3) and log_p.shape == (16,)
    assert torch.allclose(log_p, flow.log_prob(x, context), atol=1e-9)
    x.square().sum().backward()
    grads = [p.grad for p in flow.parameters()]
    assert all(g is not None for g in grads) and all(g.abs().sum() > 0 for g in grads)
    entropy = flow.entropy(context, n_samples=4)
    assert entropy.shape == (16,) and entropy.requires_grad


def test_max_log_scale_tracks_the_last_pass() -> None:
    flow = small_flow(log_scale_bound=1.5)
    context = torch.randn(64, 2, dtype=torch.float64)
    flow.log_prob(torch.randn(64, 3, dtype=torch.float64), context)
    value = flow.max_log_scale()
    assert value.shape == () and not value.requires_grad
    assert 0.0 < float(value) <= 1.5
    per_coupling = [t.last_max_log_scale for t in flow.transforms if isinstance(t, AffineCoupling)]
    assert float(value) == max(float(v) for v in per_coupling)
    # a pass with larger inputs changes the record: it is the last pass, not a running maximum
    flow.log_prob(torch.zeros(64, 3, dtype=torch.float64), torch.zeros(64, 2, dtype=torch.float64))
    assert float(flow.max_log_scale()) != float(value)


# --- the Gaussian head ------------------------------------------------------------------------------------------
GAUSSIAN_CASES = [
    dict(fixed_std=1.0),
    dict(fixed_std=0.5),
    dict(fixed_std=None),
    dict(fixed_std=None, state_dependent_std=True),
]


@pytest.mark.parametrize("case", GAUSSIAN_CASES)
def test_gaussian_head_matches_torch_normal(case: dict) -> None:
    torch.manual_seed(0)
    head = perturb(DiagGaussianHead(3, 4, hidden=(32, 32), **case).double(), scale=0.2)
    context = torch.randn(20, 4, dtype=torch.float64)
    x = torch.randn(20, 3, dtype=torch.float64)
    mean, log_std = head.mean_and_log_std(context)
    reference = torch.distributions.Normal(mean, log_std.exp().expand_as(mean))
    assert torch.allclose(head.log_prob(x, context), reference.log_prob(x).sum(-1), atol=1e-10)
    assert torch.equal(head.deterministic(context, "zero"), mean)
    assert torch.allclose(head.sample(context, temperature=0.0), mean)
    if case.get("fixed_std") is not None:
        assert torch.allclose(log_std, torch.full((3,), math.log(case["fixed_std"]), dtype=torch.float64))
    assert torch.isclose(head.max_log_scale(), log_std.abs().max())

    # Monte-Carlo entropy vs closed form 0.5 * D * (1 + log 2 pi) + sum log std; per-row MC std is sqrt(D / 2 / n)
    closed = 0.5 * 3 * (1 + math.log(2 * math.pi)) + log_std.expand_as(mean).sum(-1)
    estimate = head.entropy(context, n_samples=2000)
    assert estimate.shape == (20,)
    assert (estimate - closed).abs().max() < 6 * math.sqrt(1.5 / 2000)


def test_gaussian_best_of_n_prefers_the_centre() -> None:
    head = DiagGaussianHead(2, 3, hidden=(16,), n_samples=64)
    context = torch.randn(50, 3)
    mean = head.deterministic(context, "zero")
    best = head.deterministic(context, "best_of_n")
    assert (best - mean).norm(dim=-1).mean() < 0.5  # E||x - mu|| of a single N(mu, I) 2-D sample is ~1.25


# --- noise, state, dtype, device --------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "make",
    [
        lambda **kw: ConditionalRealNVP(3, 2, hidden=(16,), **kw),
        lambda **kw: DiagGaussianHead(3, 2, hidden=(16,), **kw),
    ],
    ids=["flow", "gaussian"],
)
def test_noise_std_only_in_training_mode(make) -> None:
    context, x = torch.randn(8, 2), torch.randn(8, 3)
    noisy = make(noise_std=0.1)
    clean = make(noise_std=0.0)
    clean.load_state_dict(noisy.state_dict())
    noisy.train()
    assert not torch.allclose(noisy.log_prob(x, context), clean.log_prob(x, context))
    noisy.eval()
    assert torch.equal(noisy.log_prob(x, context), clean.log_prob(x, context))
    clean.train()
    assert torch.equal(clean.log_prob(x, context), clean.log_prob(x, context))


def test_state_dict_holds_only_tensors_and_restores_the_flow() -> None:
    flow = perturb(ConditionalRealNVP(5, 2, permutation="random", seed=1, context_encoder=(8,), squash=True))
    state = flow.state_dict()
    assert all(type(v) is torch.Tensor for v in state.values())
    assert not any("last_max" in k or k.endswith("eye") for k in state)
    other = ConditionalRealNVP(5, 2, permutation="random", seed=2, context_encoder=(8,), squash=True)
    other.load_state_dict(state)  # the random orders travel with the state
    x, c = 0.9 * torch.tanh(torch.randn(4, 5)), torch.randn(4, 2)
    assert torch.equal(flow.log_prob(x, c), other.log_prob(x, c))
    lu = ConditionalRealNVP(3, 2, permutation="lu")
    assert all(type(v) is torch.Tensor for v in lu.state_dict().values())
    gauss = DiagGaussianHead(3, 2, hidden=(8,), fixed_std=None, state_dependent_std=True)
    assert all(type(v) is torch.Tensor for v in gauss.state_dict().values())


def test_float32_follows_the_parameters() -> None:
    flow = perturb(ConditionalRealNVP(4, 3, permutation="lu", hidden=(16,)))
    context = torch.randn(5, 3)
    x, log_p = flow.sample_and_log_prob(context)
    assert x.dtype == torch.float32 and log_p.dtype == torch.float32
    assert flow.deterministic(context, "best_of_n").dtype == torch.float32
    assert flow.max_log_scale().dtype == torch.float32
    assert flow.double().max_log_scale().dtype == torch.float64


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_without_host_sync() -> None:
    device = torch.device("cuda")
    flow = perturb(ConditionalRealNVP(8, 6, permutation="lu", context_encoder=(32,), hidden=(32,))).to(device)
    gauss = DiagGaussianHead(8, 6, hidden=(32,), fixed_std=None, state_dependent_std=True).to(device)
    context, x = torch.randn(64, 6, device=device), torch.randn(64, 8, device=device)
    torch.cuda.synchronize()
    torch.cuda.set_sync_debug_mode("error")
    try:
        for head in (flow, gauss):
            head.log_prob(x, context)
            head.sample_and_log_prob(context)
            for strategy in ("zero", "best_of_n", "temperature"):
                head.deterministic(context, strategy)
            head.max_log_scale()
    finally:
        torch.cuda.set_sync_debug_mode("default")
