"""Deployment without PyTorch: export a trained policy to one ``.npz`` and run it with NumPy alone.

Robotics users run the policy on small boards, one observation at a time. There, eager PyTorch spends most of
each call on per-operator overhead (an exact GELU on one row of 256 costs ~24 us; the whole NF-HIQL action
~2 ms); the same arithmetic in NumPy takes a fraction of that (benchmarks/RESULTS.md). The export is the
deterministic action (``u = 0`` through each flow, the mean of a Gaussian head) of the trained model;
``tests/test_deploy.py`` checks it against the PyTorch policy.

    from sb3_nfhiql.deploy import export_numpy, NumpyPolicy
    export_numpy(model, "policy.npz")          # on the training machine
    policy = NumpyPolicy("policy.npz")         # on the robot: numpy only
    action, state = policy.predict(obs, state, episode_start)
"""

from __future__ import annotations

import json
import os
from typing import Any, Optional, Union

import numpy as np

try:  # exact GELU is x * Phi(x); SciPy's ndtr is Phi in one call
    from scipy.special import ndtr as _normal_cdf
except ImportError:  # pragma: no cover - exercised on boards without SciPy

    def _normal_cdf(x: np.ndarray) -> np.ndarray:
        # Phi(x) = (1 + erf(x / sqrt 2)) / 2, erf by Abramowitz-Stegun 7.1.26 (within 1.5e-7)
        z = x * np.float32(0.7071067811865476)
        s, a = np.sign(z), np.abs(z)
        t = 1.0 / (1.0 + 0.3275911 * a)
        poly = ((((1.061405429 * t - 1.453152027) * t + 1.421413741) * t - 0.284496736) * t + 0.254829592) * t
        return (0.5 * (1.0 + s * (1.0 - poly * np.exp(-a * a)))).astype(x.dtype, copy=False)


FORMAT_VERSION = 2  # 2: LU mixing stores M[P]; 1 stored M and P^-1 apart
READABLE_VERSIONS = (1, 2)


# ---- export (needs torch) ----------------------------------------------------------------------------------
def _array(t: Any, copy: bool) -> np.ndarray:
    """A NumPy copy of a tensor, or (``copy=False``, CPU tensors) a view that sees in-place updates."""
    a = t.detach().cpu().numpy()
    return a.copy() if copy else a


def _sequential_spec(seq: Any, prefix: str, arrays: dict[str, np.ndarray], copy: bool = True) -> list[dict[str, Any]]:
    from torch import nn

    layers: list[dict[str, Any]] = []
    modules = [seq] if not isinstance(seq, nn.Sequential) else list(seq)
    for i, layer in enumerate(modules):
        name = f"{prefix}.{i}"
        if isinstance(layer, nn.Linear):
            weight = _array(layer.weight, copy=False).T  # BLAS reads the transposed view as it is
            arrays[name + ".w"] = weight.copy() if copy else weight
            arrays[name + ".b"] = _array(layer.bias, copy)
            layers.append({"type": "linear", "name": name})
        elif isinstance(layer, nn.LayerNorm):
            arrays[name + ".w"] = _array(layer.weight, copy)
            arrays[name + ".b"] = _array(layer.bias, copy)
            layers.append({"type": "layer_norm", "name": name, "eps": layer.eps})
        elif isinstance(layer, nn.GELU) and layer.approximate == "none":
            layers.append({"type": "gelu"})
        elif isinstance(layer, nn.Identity):
            continue
        else:
            raise ValueError(f"{prefix}: cannot export layer {layer!r} (expected Linear, LayerNorm, GELU)")
    return layers


def _head_spec(head: Any, prefix: str, arrays: dict[str, np.ndarray], copy: bool = True) -> dict[str, Any]:
    import torch as th

    from sb3_nfhiql.common.flows import AffineCoupling, ConditionalRealNVP, LULinear, Permutation, TanhSquash
    from sb3_nfhiql.common.heads import DiagGaussianHead

    if isinstance(head, DiagGaussianHead):
        return {
            "type": "gaussian",
            "trunk": _sequential_spec(head.trunk, f"{prefix}.trunk", arrays, copy),
            "mean": _sequential_spec(head.mean_layer, f"{prefix}.mean", arrays, copy),
        }
    if not isinstance(head, ConditionalRealNVP):
        raise ValueError(f"{prefix}: cannot export head {type(head).__name__}")
    transforms = []
    for k, t in enumerate(head.transforms):
        name = f"{prefix}.t{k}"
        if isinstance(t, AffineCoupling):
            transforms.append({"type": "coupling", "split": t.split, "bound": t.log_scale_bound,
                               "net": _sequential_spec(t.net, name, arrays, copy)})
        elif isinstance(t, Permutation):
            arrays[name + ".order"] = _array(t.order, copy)
            transforms.append({"type": "permutation", "name": name})
        elif isinstance(t, LULinear):
            with th.no_grad():
                lower, upper = t.factors()
                # forward: x solves x (L U)^T = u[P^-1], i.e. x = u[:, P^-1] @ M with M = ((L U)^T)^-1, and
                # u[:, P^-1] @ M = u @ M[P]: one matrix product at run time. A derived array, always a copy:
                # NumpyPolicy.from_policy checks the versions of the tensors it came from.
                m = th.linalg.inv((lower @ upper).T.double())[t.order].float()
            arrays[name + ".m"] = m.cpu().numpy()
            transforms.append({"type": "lu", "name": name})
        elif isinstance(t, TanhSquash):
            transforms.append({"type": "tanh"})
        else:
            raise ValueError(f"{name}: cannot export transform {type(t).__name__}")
    return {"type": "flow", "dim": head.dim, "encoder": _sequential_spec(head.context_encoder, f"{prefix}.enc", arrays, copy),
            "transforms": transforms}


def policy_spec(model: Any, copy: bool = True) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The deterministic policy of a model (or policy) as a JSON-able spec and its arrays.

    :param model: a trained algorithm or its policy
    :param copy: copy the weights (an export), or view them (CPU only: the arrays follow in-place updates)
    """
    policy = getattr(model, "policy", model)
    arrays: dict[str, np.ndarray] = {}
    for name in ("obs_mean", "obs_std", "goal_mean", "goal_std", "action_low", "action_high"):
        arrays[name] = _array(getattr(policy, name), copy)
    if hasattr(policy, "high_actor"):
        spec: dict[str, Any] = {
            "kind": "hierarchical", "subgoal_space": policy.subgoal_space, "subgoal_dim": policy.subgoal_dim,
            "subgoal_update_interval": policy.subgoal_update_interval,
            "high": _head_spec(policy.high_actor, "high", arrays, copy),
            "low": _head_spec(policy.low_actor, "low", arrays, copy),
        }
        arrays["subgoal_mean"] = _array(policy.subgoal_mean, copy)
        arrays["subgoal_std"] = _array(policy.subgoal_std, copy)
    else:
        spec = {"kind": "flat", "actor": _head_spec(policy.actor, "actor", arrays, copy)}
    spec.update(version=FORMAT_VERSION, obs_dim=policy.obs_dim, goal_dim=policy.goal_dim, action_dim=policy.action_dim)
    return spec, arrays


def export_numpy(model: Any, path: Union[str, os.PathLike]) -> str:
    """Write the deterministic policy of an NFHIQL / HIQL / GCIQL / NFGCIQL / GCBC model (or its policy) to ``path``.

    :param model: a trained algorithm or its policy
    :param path: the ``.npz`` file (written to a temporary file, then renamed)
    :return: the path written
    """
    spec, arrays = policy_spec(model)
    arrays["__spec__"] = np.frombuffer(json.dumps(spec).encode(), dtype=np.uint8)
    path = os.fspath(path)
    if not path.endswith(".npz"):
        path += ".npz"
    tmp = path + ".tmp.npz"
    np.savez(tmp, **arrays)
    os.replace(tmp, path)
    return path


# ---- run (numpy only) --------------------------------------------------------------------------------------
class NumpyPolicy:
    """The exported policy, with SB3's ``predict`` (and, for hierarchical policies, the same per-env state as
    ``NFHIQLPolicy.predict``: re-plan on episode start, goal change or every ``subgoal_update_interval`` steps).

    :param path: a file written by :func:`export_numpy`
    """

    def __init__(self, path: Union[str, os.PathLike]) -> None:
        with np.load(path) as data:
            arrays = {k: data[k] for k in data.files}
        spec = json.loads(arrays.pop("__spec__").tobytes().decode())
        if spec.get("version") not in READABLE_VERSIONS:
            raise ValueError(f"{path}: expected format version {FORMAT_VERSION} (or 1), found {spec.get('version')}")
        self._setup(spec, arrays)

    @classmethod
    def from_policy(cls, model: Any) -> "NumpyPolicy":
        """The NumPy policy of a model in memory, on views of its CPU weights (no file, no copy): what the
        package's policies run for ``predict(..., deterministic=True)`` on the CPU."""
        from sb3_nfhiql.common.flows import LULinear

        self = cls.__new__(cls)
        self._setup(*policy_spec(model, copy=False))
        policy = getattr(model, "policy", model)
        # The views follow in-place updates; the derived arrays (LU inverses) are redone when their tensors change.
        self._sources = [(t, t._version) for m in policy.modules() if isinstance(m, LULinear) for t in m.parameters()]
        return self

    def stale(self) -> bool:
        """Whether a tensor a derived array was computed from has changed in place since (always False for a
        policy loaded from a file)."""
        return any(t._version != version for t, version in self._sources)

    def _setup(self, spec: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        self.spec, self.arrays = spec, arrays
        self._sources: list[tuple[Any, int]] = []
        #: entries of the largest weight matrix: ``rows * largest_layer`` sizes the biggest product of a call
        self.largest_layer = max((a.size for k, a in arrays.items() if k.endswith(".w") and a.ndim == 2), default=0)
        self.obs_dim, self.goal_dim = self.spec["obs_dim"], self.spec["goal_dim"]
        a = self.arrays
        self._obs_scale = (a["obs_mean"], a["obs_std"])
        self._goal_scale = (a["goal_mean"], a["goal_std"])
        names = ("high", "low") if self.spec["kind"] == "hierarchical" else ("actor",)
        self._heads = {name: self._head(self.spec[name]) for name in names}

    # The spec is resolved into tuples of arrays once, at load: a call then does arithmetic and nothing else.
    def _layers(self, layers: list[dict[str, Any]]) -> list[tuple[Any, ...]]:
        a = self.arrays
        out: list[tuple[Any, ...]] = []
        for layer in layers:
            name = layer.get("name", "")
            if layer["type"] == "linear":
                out.append(("linear", a[name + ".w"], a[name + ".b"]))
            elif layer["type"] == "layer_norm":
                out.append(("layer_norm", a[name + ".w"], a[name + ".b"], layer["eps"]))
            else:
                out.append(("gelu",))
        return out

    def _head(self, head: dict[str, Any]) -> tuple[Any, ...]:
        if head["type"] == "gaussian":
            return ("gaussian", self._layers(head["trunk"] + head["mean"]))
        steps: list[tuple[Any, ...]] = []
        for t in head["transforms"]:
            if t["type"] == "coupling":
                steps.append(("coupling", t["split"], t["bound"], self._layers(t["net"])))
            elif t["type"] == "permutation":
                order = self.arrays[t["name"] + ".order"]
                if np.array_equal(order, np.arange(len(order))[::-1]):
                    steps.append(("reverse",))  # a view: no gather
                else:
                    steps.append(("permutation", order))
            elif t["type"] == "lu":
                m = self.arrays[t["name"] + ".m"]
                if t["name"] + ".order" in self.arrays:  # format 1: x = u[:, P^-1] @ M = u @ M[P]
                    m = m[np.argsort(self.arrays[t["name"] + ".order"])]
                steps.append(("lu", m))
            else:
                steps.append(("tanh",))
        return ("flow", head["dim"], self._layers(head["encoder"]), steps)

    @staticmethod
    def _sequential(layers: list[tuple[Any, ...]], x: np.ndarray) -> np.ndarray:
        # In place wherever the array is one this loop made: at batch 1 each temporary costs as much as the math.
        for layer in layers:
            if layer[0] == "linear":
                x = x @ layer[1]
                x += layer[2]
            elif layer[0] == "layer_norm":
                x = x - x.mean(-1, keepdims=True)
                std = np.mean(x * x, axis=-1, keepdims=True)
                std += layer[3]
                np.sqrt(std, out=std)
                x /= std
                x *= layer[1]
                x += layer[2]
            else:  # exact GELU: x * Phi(x)
                x = x * _normal_cdf(x)
        return x.astype(np.float32, copy=False)

    def _head_mode(self, head: tuple[Any, ...], context: np.ndarray) -> np.ndarray:
        """The deterministic output: the mean of a Gaussian, ``f(0; c)`` of a flow."""
        if head[0] == "gaussian":
            return self._sequential(head[1], context)
        _, dim, encoder, steps = head
        features = self._sequential(encoder, context)
        x = np.zeros((len(context), dim), np.float32)
        for step in steps:
            if step[0] == "coupling":
                _, split, bound, net = step
                kept, rest = x[:, :split], x[:, split:]
                out = self._sequential(net, np.concatenate([kept, features], axis=-1))
                half = out.shape[1] // 2
                shift, log_scale = out[:, :half], out[:, half:]  # views: updated in place below
                if bound is not None:
                    log_scale /= bound
                    np.tanh(log_scale, out=log_scale)
                    log_scale *= bound
                np.exp(log_scale, out=log_scale)
                rest *= log_scale  # x is this loop's own array (zeros, a permuted copy, or a view): no concatenation
                rest += shift
            elif step[0] == "reverse":
                x = x[:, ::-1]  # the couplings after it update this view in place, i.e. the array they own
            elif step[0] == "permutation":
                x = x[:, step[1]]
            elif step[0] == "lu":
                x = x @ step[1]
            else:
                x = np.tanh(x)
        return x

    def _clip(self, actions: np.ndarray) -> np.ndarray:
        return np.minimum(np.maximum(actions, self.arrays["action_low"]), self.arrays["action_high"])

    def _propose(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        s = (obs - self._obs_scale[0]) / self._obs_scale[1]
        g = (goal - self._goal_scale[0]) / self._goal_scale[1]
        z = self._head_mode(self._heads["high"], np.concatenate([s, g], axis=-1))
        if self.spec["subgoal_space"] == "rep":
            norm = np.sqrt(np.square(z).sum(axis=-1, keepdims=True))
            norm += 1e-6
            z = z * (np.sqrt(z.shape[-1]) / norm)
        return z.astype(np.float32)

    def _act(self, obs: np.ndarray, subgoal: np.ndarray) -> np.ndarray:
        s = (obs - self._obs_scale[0]) / self._obs_scale[1]
        return self._clip(self._head_mode(self._heads["low"], np.concatenate([s, subgoal], axis=-1)))

    def predict(
        self,
        observation: dict[str, np.ndarray],
        state: Optional[tuple[np.ndarray, ...]] = None,
        episode_start: Optional[np.ndarray] = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Optional[tuple[np.ndarray, ...]]]:
        """Deterministic action(s) for a Dict observation, unbatched or ``(n_envs, dim)``."""
        from sb3_nfhiql.common.hierarchy import as_goal_batch, hierarchical_step

        obs, goal, unbatched = as_goal_batch(observation, self.obs_dim, self.goal_dim)
        if self.spec["kind"] == "flat":
            s = (obs - self._obs_scale[0]) / self._obs_scale[1]
            g = (goal - self._goal_scale[0]) / self._goal_scale[1]
            actions = self._clip(self._head_mode(self._heads["actor"], np.concatenate([s, g], axis=-1)))
        else:
            actions, state = hierarchical_step(
                obs, goal, state, episode_start, self.spec["subgoal_update_interval"], self._propose, self._act
            )
        return (actions[0] if unbatched else actions), state
