"""Training fingerprints: a few seeded gradient steps of every algorithm, then actions on fixed observations.

A refactoring that changes no numbers keeps these bit for bit on one machine. The stored values
(``tests/data/fingerprints.json``) are compared with a tolerance, so that another CPU's kernels pass too; the
exact check runs from the command line, before and after a change, on the same machine:

    python tests/test_fingerprint.py --write /tmp/before.json   # before the change
    python tests/test_fingerprint.py --check /tmp/before.json   # after it: exit status 1 on any difference
"""

from __future__ import annotations

import hashlib
import json
import pathlib
import sys
from typing import Any

import numpy as np
import pytest
import torch as th

STORED = pathlib.Path(__file__).parent / "data" / "fingerprints.json"
TINY_FLOW = dict(n_couplings=2, hidden=(16, 16))
TINY_GAUSSIAN = dict(hidden=(16, 16))

# name -> (algorithm, constructor arguments); every registered algorithm appears, flows with each mixing kind.
CASES: dict[str, tuple[str, dict[str, Any]]] = {
    "nfhiql": (
        "nfhiql",
        dict(
            subgoal_steps=5,
            policy_kwargs=dict(value_hidden=(16, 16), high_actor_kwargs=TINY_FLOW, low_actor_kwargs=TINY_FLOW),
        ),
    ),
    "nfhiql-state-lu": (
        "nfhiql",
        dict(
            subgoal_steps=5,
            subgoal_space="state",
            policy_kwargs=dict(
                value_hidden=(16, 16),
                normalize_observations=True,
                high_actor_kwargs=dict(TINY_FLOW, permutation="lu", context_encoder=(16,)),
                low_actor_kwargs=dict(TINY_FLOW, permutation="random", squash=True),
            ),
        ),
    ),
    "hiql": (
        "hiql",
        dict(
            subgoal_steps=5,
            policy_kwargs=dict(value_hidden=(16, 16), high_actor_kwargs=TINY_GAUSSIAN, low_actor_kwargs=TINY_GAUSSIAN),
        ),
    ),
    "gciql": ("gciql", dict(policy_kwargs=dict(value_hidden=(16, 16), actor_kwargs=TINY_GAUSSIAN))),
    "nfgciql": ("nfgciql", dict(policy_kwargs=dict(value_hidden=(16, 16), actor_kwargs=TINY_FLOW))),
    "gcbc": ("gcbc", dict(policy_kwargs=dict(actor_kwargs=TINY_GAUSSIAN))),
    "gcbc-flow": ("gcbc", dict(policy_kwargs=dict(actor_head="flow", actor_kwargs=TINY_FLOW))),
    "gcivl": ("gcivl", dict(policy_kwargs=dict(value_hidden=(16, 16), actor_kwargs=TINY_GAUSSIAN))),
}


def _dataset() -> Any:
    sys.path.insert(0, str(pathlib.Path(__file__).parent))
    from conftest import point_dataset

    return point_dataset(num_episodes=6, length=41)


def fingerprint(case: str) -> dict[str, Any]:
    """Parameters after 4 seeded steps (hash and norms) and actions of both predict modes on fixed observations."""
    from sb3_nfhiql.algos import get_algo

    algo, kwargs = CASES[case]
    th.set_num_threads(1)
    model = get_algo(algo)(dataset=_dataset(), batch_size=32, seed=3, device="cpu", **kwargs)
    model.learn(4)
    state = model.policy.state_dict()
    digest = hashlib.sha256()
    for name in sorted(state):
        digest.update(name.encode())
        digest.update(state[name].detach().cpu().contiguous().numpy().tobytes())
    rng = np.random.default_rng(0)
    obs = {
        "observation": rng.uniform(0, 1, (3, 2)).astype(np.float32),
        "desired_goal": rng.uniform(0, 1, (3, 2)).astype(np.float32),
    }
    deterministic, _ = model.predict(obs, deterministic=True)  # the NumPy pass on the CPU
    model.policy.numpy_predict = False
    deterministic_torch, _ = model.predict(obs, deterministic=True)
    th.manual_seed(0)
    stochastic, _ = model.predict(obs, deterministic=False)
    return {
        "sha256": digest.hexdigest(),
        "norms": {name: float(t.double().norm()) for name, t in sorted(state.items()) if t.is_floating_point()},
        "deterministic": np.asarray(deterministic, np.float64).ravel().tolist(),
        "deterministic_torch": np.asarray(deterministic_torch, np.float64).ravel().tolist(),
        "stochastic": np.asarray(stochastic, np.float64).ravel().tolist(),
    }


def all_fingerprints() -> dict[str, dict[str, Any]]:
    return {case: fingerprint(case) for case in CASES}


@pytest.mark.parametrize("case", sorted(CASES))
def test_fingerprint_matches_stored(case: str) -> None:
    stored = json.loads(STORED.read_text())[case]
    found = fingerprint(case)
    assert sorted(found["norms"]) == sorted(stored["norms"])
    for name, norm in stored["norms"].items():
        assert found["norms"][name] == pytest.approx(norm, rel=1e-4, abs=1e-5), name
    for mode in ("deterministic", "deterministic_torch", "stochastic"):
        np.testing.assert_allclose(found[mode], stored[mode], rtol=1e-4, atol=1e-4, err_msg=mode)


def main(argv: list[str]) -> int:
    if len(argv) != 2 or argv[0] not in ("--write", "--check"):
        print("usage: python tests/test_fingerprint.py --write FILE | --check FILE", file=sys.stderr)
        return 2
    found = all_fingerprints()
    path = pathlib.Path(argv[1])
    if argv[0] == "--write":
        path.write_text(json.dumps(found, indent=1, sort_keys=True) + "\n")
        print(f"wrote {len(found)} fingerprints to {path}")
        return 0
    expected = json.loads(path.read_text())
    differ = [case for case in sorted(set(expected) | set(found)) if expected.get(case) != found.get(case)]
    for case in sorted(set(expected) | set(found)):
        print(f"{case:16s} {'bit-identical' if case not in differ else 'DIFFERS'}")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
