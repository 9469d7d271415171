"""The NumPy runtime of exported policies: runs a policy's spec (:meth:`GoalConditionedPolicy.numpy_spec`) with
NumPy alone. This module imports no torch, directly or not: deployment boards run it without torch, gymnasium,
SB3 or SciPy (where SciPy is there, its ``ndtr`` computes the exact GELU in one call).

A spec is JSON-able data plus named arrays, written by the layers themselves (each layer's ``export``, next to its
``forward``). The runtime resolves a spec into tuples of arrays once, at load, so that a call does arithmetic and
nothing else; the arithmetic is the one measured in benchmarks/studies/speed/history.md (in place wherever an array
is the runtime's own, the reversal as a view, LU mixing folded into one matrix).

Spec of a policy (format 3; formats 1 and 2 stated no contexts and get those of the package's policies)::

    {"version": 3, "kind": "hierarchical", "obs_dim": 4, "goal_dim": 2, "action_dim": 2,
     "subgoal_space": "rep", "subgoal_dim": 10, "subgoal_update_interval": 1,
     "high_context": ["obs", "goal"], "subgoal": "length_normalize", "low_context": ["obs", "subgoal"],
     "high": {"type": "flow", "strategy": "zero", "dim": 10, "encoder": [], "transforms": [...]},
     "low": {"type": "gaussian", "strategy": "zero", "trunk": [...], "mean": [...]}}

``"kind": "flat"`` has ``"actor_context"`` and ``"actor"`` instead. Context inputs: ``"obs"`` and ``"goal"`` are
the standardised observation and goal (arrays ``obs_mean``, ``obs_std``, ``goal_mean``, ``goal_std``),
``"subgoal"`` the subgoal; every action is clipped to ``action_low`` / ``action_high``.
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Iterable
from typing import Any

import numpy as np

from sb3_nfhiql.common.export.hierarchy import PolicyState, as_goal_batch, episode_starts, hierarchical_step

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


# 3: contexts, subgoal post-processing and head strategies stated in the spec; 2: LU mixing stores M[P];
# 1 stored M and P^-1 apart
FORMAT_VERSION = 3
READABLE_VERSIONS = (1, 2, 3)
#: The deterministic strategies of a head that the runtime runs ("zero": ``u = 0`` through the head).
RUNTIME_STRATEGIES = ("zero", "mode")
#: The inputs each context may name, by head.
CONTEXT_INPUTS = {"actor": ("obs", "goal"), "high": ("obs", "goal"), "low": ("obs", "subgoal")}
#: What may happen to the high head's output before it is a subgoal (None: nothing).
SUBGOAL_STEPS = (None, "length_normalize")

NOT_AN_EXPORT = (
    "{path}: not an exported policy ({why}); write one with sb3_nfhiql.deploy.export_numpy(model, 'policy.npz') "
    "from a trained model (a model .zip loads with its algorithm's .load, e.g. NFHIQL.load)"
)


def length_normalize(z: np.ndarray) -> np.ndarray:
    """Onto the sphere of radius ``sqrt(d)``, as ``sb3_nfhiql.common.nn.networks.length_normalize`` (eps 1e-6).

    :param z: ``[n, d]`` float32
    """
    norm = np.sqrt(np.square(z).sum(axis=-1, keepdims=True))
    norm += 1e-6
    return z * (np.sqrt(z.shape[-1]) / norm)


class SpecRunner:
    """Exported layer, head and ensemble specs, resolved against their arrays, and the NumPy ops that run them.

    :param arrays: the arrays the specs name
    """

    def __init__(self, arrays: dict[str, np.ndarray]) -> None:
        self.arrays = arrays

    # ---- one-off runs (what tests compare with each layer's torch forward) -----------------------------------
    def run_layers(self, layers: list[dict[str, Any]], x: np.ndarray) -> np.ndarray:
        """An MLP's spec (``export_mlp``) applied to ``x``.

        :param layers: the spec
        :param x: ``[n, in]`` float32
        """
        return self._sequential(self._layers(layers), x)

    def run_transform(self, transform: dict[str, Any], x: np.ndarray, features: np.ndarray) -> np.ndarray:
        """One flow transform's spec applied to ``x`` (a copy of it: the runtime updates its own arrays in place).

        :param transform: the spec
        :param x: ``[n, dim]`` float32
        :param features: ``[n, features]`` context features
        """
        return self._step(self._transform(transform), np.array(x, np.float32), features)

    def run_head(self, head: dict[str, Any], context: np.ndarray) -> np.ndarray:
        """A head's deterministic output from its spec.

        :param head: the spec
        :param context: ``[n, context_dim]`` float32
        """
        return self._head_mode(self._head(head), context)

    def run_ensemble(self, ensemble: dict[str, Any], x: np.ndarray) -> np.ndarray:
        """An ensemble's spec applied to ``x``: ``[n_members, n, out]``.

        :param ensemble: the spec (``EnsembleMLP.export``)
        :param x: ``[n, in]`` (shared by the members) or ``[n_members, n, in]``
        """
        return self._ensemble_forward(self._ensemble(ensemble), x)

    # ---- resolution: the spec into tuples of arrays, once -----------------------------------------------------
    def _layers(self, layers: list[dict[str, Any]]) -> list[tuple[Any, ...]]:
        a = self.arrays
        out: list[tuple[Any, ...]] = []
        for layer in layers:
            name = layer.get("name", "")
            if layer["type"] == "linear":
                out.append(("linear", a[name + ".w"], a[name + ".b"]))
            elif layer["type"] == "layer_norm":
                out.append(("layer_norm", a[name + ".w"], a[name + ".b"], layer["eps"]))
            elif layer["type"] == "gelu":
                out.append(("gelu",))
            else:
                raise ValueError(f"layer {name or layer}: unknown type {layer['type']!r}")
        return out

    def _transform(self, t: dict[str, Any]) -> tuple[Any, ...]:
        if t["type"] == "coupling":
            return ("coupling", t["split"], t["bound"], self._layers(t["net"]))
        if t["type"] == "permutation":
            order = self.arrays[t["name"] + ".order"]
            if np.array_equal(order, np.arange(len(order))[::-1]):
                return ("reverse",)  # a view: no gather
            return ("permutation", order)
        if t["type"] == "lu":
            m = self.arrays[t["name"] + ".m"]
            if t["name"] + ".order" in self.arrays:  # format 1: x = u[:, P^-1] @ M = u @ M[P]
                m = m[np.argsort(self.arrays[t["name"] + ".order"])]
            return ("lu", m)
        if t["type"] == "tanh":
            return ("tanh",)
        raise ValueError(f"flow transform: unknown type {t['type']!r}")

    def _head(self, head: dict[str, Any]) -> tuple[Any, ...]:
        strategy = head.get("strategy", "zero")  # formats 1 and 2 exported "zero" only
        if strategy not in RUNTIME_STRATEGIES:
            raise ValueError(f"head: deterministic strategy {strategy!r} has no NumPy pass ({RUNTIME_STRATEGIES})")
        if head["type"] == "gaussian":
            return ("gaussian", self._layers(head["trunk"] + head["mean"]))
        if head["type"] != "flow":
            raise ValueError(f"head: unknown type {head['type']!r}")
        steps = [self._transform(t) for t in head["transforms"]]
        points = self.arrays[head["points"]] if strategy == "mode" else None
        return ("flow", head["dim"], self._layers(head["encoder"]), steps, points)

    def _ensemble(self, spec: dict[str, Any]) -> list[list[tuple[Any, ...]]]:
        """One layer list per member, on views of the stacked arrays.

        :param spec: the ensemble's spec
        """
        a, members = self.arrays, []
        for m in range(spec["n"]):
            layers: list[tuple[Any, ...]] = []
            for i in range(spec["depth"]):
                name = f"{spec['name']}.{i}"
                layers.append(("linear", a[name + ".w"][m], a[name + ".b"][m, 0]))
                if i < spec["depth"] - 1:
                    layers.append(("gelu",))
                    if spec["layer_norm"]:
                        layers.append(("layer_norm", a[name + ".ln_w"][m, 0], a[name + ".ln_b"][m, 0], spec["eps"]))
            members.append(layers)
        return members

    # ---- the arithmetic -------------------------------------------------------------------------------------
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

    @classmethod
    def _step(
        cls, step: tuple[Any, ...], x: np.ndarray, features: np.ndarray, log_det: np.ndarray | None = None
    ) -> np.ndarray:
        """One transform on ``x``, which must be the caller's own array: a coupling updates it in place.

        :param step: the resolved transform
        :param x: ``[n, dim]``
        :param features: ``[n, features]`` context features, read by couplings
        :param log_det: ``[n]``, where ``log|det dx/du|`` is accumulated (None: not computed). The LU mixing's
            is the same for every row and is left out: only differences between rows are used.
        """
        if step[0] == "coupling":
            _, split, bound, net = step
            kept, rest = x[:, :split], x[:, split:]
            out = cls._sequential(net, np.concatenate([kept, features], axis=-1))
            half = out.shape[1] // 2
            shift, log_scale = out[:, :half], out[:, half:]  # views: updated in place below
            if bound is not None:
                log_scale /= bound
                np.tanh(log_scale, out=log_scale)
                log_scale *= bound
            if log_det is not None:
                log_det += log_scale.sum(-1)
            np.exp(log_scale, out=log_scale)
            rest *= log_scale  # x is this loop's own array (zeros, a permuted copy, or a view): no concatenation
            rest += shift
            return x
        if step[0] == "reverse":
            return x[:, ::-1]  # the couplings after it update this view in place, i.e. the array they own
        if step[0] == "permutation":
            return x[:, step[1]]
        if step[0] == "lu":
            return x @ step[1]
        if log_det is not None:  # log(1 - tanh(y)^2), without the cancellation for large |y|
            log_det += (2.0 * (np.log(2.0) - x - np.logaddexp(0.0, -2.0 * x))).sum(-1)
        return np.tanh(x)

    @classmethod
    def _head_mode(cls, head: tuple[Any, ...], context: np.ndarray) -> np.ndarray:
        """The deterministic output: the mean of a Gaussian, ``f(0; c)`` of a flow.

        :param head: the resolved head
        :param context: ``[n, context_dim]``
        """
        if head[0] == "gaussian":
            return cls._sequential(head[1], context)
        _, dim, encoder, steps, points = head
        features = cls._sequential(encoder, context)
        if points is not None:
            return cls._flow_mode(steps, points, features)
        x = np.zeros((len(context), dim), np.float32)
        for step in steps:
            x = cls._step(step, x, features)
        return x

    @classmethod
    def _flow_mode(cls, steps: list[tuple[Any, ...]], points: np.ndarray, features: np.ndarray) -> np.ndarray:
        """The "mode" strategy: of the fixed base points, the output of highest log-density, per row.

        :param steps: the resolved transforms
        :param points: ``[n_points, dim]`` base points (``u = 0`` first)
        :param features: ``[n, features]``
        """
        n_points, rows = len(points), len(features)
        u = np.repeat(points, rows, axis=0)  # point-major, as the PyTorch head
        x = u.copy()
        log_p = -0.5 * np.square(u).sum(-1)
        log_det = np.zeros(len(u), np.float32)
        tiled = np.tile(features, (n_points, 1))
        for step in steps:
            x = cls._step(step, x, tiled, log_det)
        log_p -= log_det
        best = log_p.reshape(n_points, rows).argmax(0)
        return np.ascontiguousarray(x.reshape(n_points, rows, -1)[best, np.arange(rows)])

    @classmethod
    def _ensemble_forward(cls, members: list[list[tuple[Any, ...]]], x: np.ndarray) -> np.ndarray:
        """``[n_members, n, out]``.

        :param members: the resolved ensemble
        :param x: ``[n, in]`` (shared) or ``[n_members, n, in]``
        """
        return np.stack([cls._sequential(layers, x if x.ndim == 2 else x[m]) for m, layers in enumerate(members)])


def acting_policy(model: Any) -> Any:
    """The policy that acts for ``model``: its ``acting_policy`` (the averaged weights of a model trained with
    ``ema_decay``), else its ``policy``; a policy stands for itself."""
    found = getattr(model, "acting_policy", None)
    return found if found is not None else getattr(model, "policy", model)


class NumpyPolicy(SpecRunner):
    """The exported policy, with SB3's ``predict`` (and, for hierarchical policies, the same per-env state as
    ``NFHIQLPolicy.predict``: re-plan on episode start, goal change or every ``subgoal_update_interval`` steps).

    :param path: a file written by ``sb3_nfhiql.deploy.export_numpy``
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self._setup(*read_export(path))

    @classmethod
    def from_spec(
        cls, spec: dict[str, Any], arrays: dict[str, np.ndarray], sources: Iterable[Any] = ()
    ) -> NumpyPolicy:
        """The policy of a spec in memory (no file).

        :param spec: the policy's spec
        :param arrays: its arrays (views of live weights follow their in-place updates)
        :param sources: tensors (anything with a ``_version``) the spec's derived arrays were computed from:
            :meth:`stale` says when one has changed in place since
        """
        self = cls.__new__(cls)
        self._setup(spec, arrays)
        self._sources = [(t, t._version) for t in sources]
        return self

    @classmethod
    def from_policy(cls, model: Any) -> NumpyPolicy:
        """The NumPy policy of a model in memory, on views of its CPU weights (no file, no copy): what the
        package's policies run for ``predict(..., deterministic=True)`` on the CPU.

        :param model: an algorithm or its policy
        """
        policy = acting_policy(model)
        exported = policy.numpy_spec(copy=False)
        if exported is None:
            raise ValueError(f"{type(policy).__name__}: no NumPy pass (its numpy_spec is None)")
        return cls.from_spec(*exported, sources=policy.numpy_sources())

    def stale(self) -> bool:
        """Whether a tensor a derived array was computed from has changed in place since (always False for a
        policy loaded from a file)."""
        return any(t._version != version for t, version in self._sources)

    def _setup(self, spec: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        SpecRunner.__init__(self, arrays)
        self.spec = spec = with_contexts(spec)
        self._sources: list[tuple[Any, int]] = []
        #: entries of the largest weight matrix: ``rows * largest_layer`` sizes the biggest product of a call
        self.largest_layer = max((a.size for k, a in arrays.items() if k.endswith(".w") and a.ndim == 2), default=0)
        self.obs_dim, self.goal_dim = spec["obs_dim"], spec["goal_dim"]
        self._obs_scale = (arrays["obs_mean"], arrays["obs_std"])
        self._goal_scale = (arrays["goal_mean"], arrays["goal_std"])
        names = ("high", "low") if spec["kind"] == "hierarchical" else ("actor",)
        self._contexts = {name: tuple(spec[name + "_context"]) for name in names}
        self._heads = {name: self._head(spec[name]) for name in names}
        self._subgoal = spec.get("subgoal")
        #: rows a head runs per observation (its base points for the "mode" strategy): the products of a call are
        #: ``rows * rows_per_observation`` high
        self.rows_per_observation = max(
            (len(h[4]) for h in self._heads.values() if h[0] == "flow" and h[4] is not None), default=1
        )

    def _context(self, head: str, obs: np.ndarray, other: np.ndarray) -> np.ndarray:
        """The context of ``head`` as its spec states it.

        :param head: "actor", "high" or "low"
        :param obs: raw observations ``[n, obs_dim]``
        :param other: raw goals (actor, high) or subgoals (low)
        """
        parts = []
        for name in self._contexts[head]:
            if name == "obs":
                parts.append((obs - self._obs_scale[0]) / self._obs_scale[1])
            elif name == "goal":
                parts.append((other - self._goal_scale[0]) / self._goal_scale[1])
            else:  # the subgoal, as the high level proposed it
                parts.append(other)
        return np.concatenate(parts, axis=-1)

    def _clip(self, actions: np.ndarray) -> np.ndarray:
        return np.minimum(np.maximum(actions, self.arrays["action_low"]), self.arrays["action_high"])

    def _propose(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        z = self._head_mode(self._heads["high"], self._context("high", obs, goal))
        if self._subgoal == "length_normalize":
            z = length_normalize(z)
        return z.astype(np.float32)

    def _act(self, obs: np.ndarray, subgoal: np.ndarray) -> np.ndarray:
        return self._clip(self._head_mode(self._heads["low"], self._context("low", obs, subgoal)))

    def predict(
        self,
        observation: dict[str, np.ndarray],
        state: PolicyState | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, PolicyState | None]:
        """Deterministic action(s) for a Dict observation, unbatched or ``(n_envs, dim)``.

        :param observation: Dict with ``observation`` and ``desired_goal`` (finite values)
        :param state: the previous state of a hierarchical policy (None: plan for every env), as ``predict``
            returned it; ignored by a flat policy
        :param episode_start: ``[n_envs]`` bools, one per env
        :param deterministic: ignored: the export is the deterministic policy
        :return: actions and the next state (None for a flat policy)
        """
        obs, goal, unbatched = as_goal_batch(observation, self.obs_dim, self.goal_dim)
        if self.spec["kind"] == "flat":
            episode_starts(episode_start, len(obs))  # unused by a flat policy, but a wrong length is a caller's bug
            actions = self._clip(self._head_mode(self._heads["actor"], self._context("actor", obs, goal)))
        else:
            actions, state = hierarchical_step(
                obs, goal, state, episode_start, self.spec["subgoal_update_interval"], self._propose, self._act,
                subgoal_dim=self.spec.get("subgoal_dim"),
            )
        return (actions[0] if unbatched else actions), state


def with_contexts(spec: dict[str, Any]) -> dict[str, Any]:
    """``spec`` checked, with the contexts and subgoal step that formats 1 and 2 left unsaid filled in.

    :param spec: a policy spec
    :raises ValueError: for a spec the runtime cannot run
    """
    version = spec.get("version")
    if version not in READABLE_VERSIONS:
        raise ValueError(f"expected format version {FORMAT_VERSION} (or {READABLE_VERSIONS}), found {version}")
    kind = spec.get("kind")
    if kind not in ("flat", "hierarchical"):
        raise ValueError(f"spec: expected kind 'flat' or 'hierarchical', found {kind!r}")
    spec = dict(spec)
    if version < 3:  # what the package's policies computed then
        if kind == "flat":
            spec["actor_context"] = ["obs", "goal"]
        else:
            spec.update(high_context=["obs", "goal"], low_context=["obs", "subgoal"],
                        subgoal="length_normalize" if spec["subgoal_space"] == "rep" else None)
    for head in ("high", "low") if kind == "hierarchical" else ("actor",):
        context = spec.get(head + "_context")
        if not context or not set(context) <= set(CONTEXT_INPUTS[head]):
            raise ValueError(f"spec: {head}_context must list inputs among {CONTEXT_INPUTS[head]}, found {context!r}")
    if kind == "hierarchical" and spec.get("subgoal") not in SUBGOAL_STEPS:
        raise ValueError(f"spec: subgoal must be one of {SUBGOAL_STEPS}, found {spec.get('subgoal')!r}")
    return spec


def read_export(path: str | os.PathLike) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The spec and arrays of a file written by ``export_numpy``.

    :param path: the ``.npz`` file
    :raises ValueError: for a file that is not an export (a model zip, another ``.npz``, ...) or whose format
        this runtime cannot read
    """
    try:
        data = np.load(path, allow_pickle=False)
    except (FileNotFoundError, IsADirectoryError, PermissionError):
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
        raise ValueError(NOT_AN_EXPORT.format(path=path, why=f"NumPy cannot read it: {error}")) from error
    if not hasattr(data, "files"):  # one .npy array
        raise ValueError(NOT_AN_EXPORT.format(path=path, why="a single array"))
    with data:
        if "__spec__" not in data.files:
            raise ValueError(NOT_AN_EXPORT.format(path=path, why="no '__spec__' entry"))
        try:
            arrays = {k: data[k] for k in data.files}
            spec = json.loads(arrays.pop("__spec__").tobytes().decode())
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
            raise ValueError(NOT_AN_EXPORT.format(path=path, why=f"unreadable: {error}")) from error
    if not isinstance(spec, dict) or spec.get("version") not in READABLE_VERSIONS:
        found = spec.get("version") if isinstance(spec, dict) else spec
        raise ValueError(f"{path}: expected format version {FORMAT_VERSION} (or {READABLE_VERSIONS}), found {found}")
    return spec, arrays
