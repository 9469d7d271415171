"""The shipped YAML files (zoo_configs/*.yml): complete for rl-zoo's plain ``yaml.safe_load``, resolved by
``read_hyperparams`` exactly as the 0.4.0 files were (save the tuned CPU entries of 0.4.2, listed apart), and user
files written the older way still merged."""

from __future__ import annotations

import hashlib
import json
import pathlib
import re
from typing import Any

import pytest
import yaml

from sb3_nfhiql.algos import ALGO_PATHS, get_algo
from sb3_nfhiql.hyperparams import (
    RESERVED_KEYS,
    constructor_keys,
    eval_policy_kwargs,
    is_complete_entry,
    read_hyperparams,
)

CONFIGS = pathlib.Path(__file__).resolve().parent.parent / "zoo_configs"
ENV = "pointmaze-medium-navigate-v0"
ENVS = (
    "pointmaze-medium-navigate-v0", "pointmaze-large-navigate-v0", "antmaze-medium-navigate-v0",
    "antmaze-large-navigate-v0", "antsoccer-medium-navigate-v0", "antsoccer-arena-navigate-v0",
    "cube-single-play-v0", "scene-play-v0",
)
# An env id no file lists: every reader falls back to ``default`` (as rl-zoo does).
UNLISTED = "unlisted-env-v0"

# ---- What the 0.4.0 reader (``default`` <- ``ENV`` <- ``ENV@PRESET``) gave on the 0.4.0 files, written out.
_COMMON = {
    "n_timesteps": 1000000, "policy": "MultiInputPolicy", "learning_rate": 0.0003, "batch_size": 1024,
    "discount": 0.99, "actor_p_curgoal": 0.0, "actor_p_trajgoal": 1.0, "actor_p_randomgoal": 0.0, "eval_episodes": 50,
}
_VALUE = {"tau": 0.005, "expectile": 0.7, "value_p_curgoal": 0.2, "value_p_trajgoal": 0.5, "value_p_randomgoal": 0.3}
_HIER = {**_COMMON, **_VALUE, "high_alpha": 3.0, "low_alpha": 3.0, "rep_dim": 10, "subgoal_space": "rep"}
_CPU = {"n_timesteps": 10000, "batch_size": 256, "compile_losses": True, "eval_episodes": 10}
_FLOW_AUTHORS = (
    "dict(n_couplings=6, hidden=(320, 256), permutation='lu', layer_norm=True, context_encoder=(512, 512, 512, 512), "
    "context_features=64)"
)
_AUTHORS = {
    "batch_size": 256, "expectile": 0.9, "high_alpha": 0.3, "low_alpha": 0.3, "subgoal_steps": 40,
    "subgoal_space": "state",
    "policy_kwargs": f"dict(value_hidden=(512, 512, 512), optimizer_class=th.optim.AdamW, "
                     f"high_actor_kwargs={_FLOW_AUTHORS}, low_actor_kwargs={_FLOW_AUTHORS})",
}


def _hier_kwargs(actor: str) -> str:
    return f"dict(value_hidden=(512, 512, 512), high_actor_kwargs={actor}, low_actor_kwargs={actor})"


def _cpu_hier_kwargs(actor: str) -> str:
    return f"dict(value_hidden=(256, 256, 256), high_actor_kwargs={actor}, low_actor_kwargs={actor})"


# Per file: the ``default`` entry, what each env entry adds, and the presets (env, preset) -> what they add.
_FILES: dict[str, tuple[dict[str, Any], dict[str, dict[str, Any]], dict[str, dict[str, Any]]]] = {
    "gcbc": (
        {**_COMMON, "policy_kwargs": "dict(actor_kwargs=dict(hidden=(512, 512, 512)))"},
        {},
        {"cpu": {**_CPU, "policy_kwargs": "dict(actor_kwargs=dict(hidden=(256, 256, 256)))"}},
    ),
    "gciql": (
        {**_COMMON, **_VALUE, "alpha": 3.0,
         "policy_kwargs": "dict(value_hidden=(512, 512, 512), actor_kwargs=dict(hidden=(512, 512, 512)))"},
        {},
        {"cpu": {**_CPU, "policy_kwargs":
                 "dict(value_hidden=(256, 256, 256), actor_kwargs=dict(hidden=(256, 256, 256)))"}},
    ),
    "nfgciql": (
        {**_COMMON, **_VALUE, "alpha": 3.0,
         "policy_kwargs": "dict(value_hidden=(512, 512, 512), actor_kwargs=dict(n_couplings=4, hidden=(256, 256)))"},
        {},
        {"cpu": {**_CPU, "policy_kwargs":
                 "dict(value_hidden=(256, 256, 256), actor_kwargs=dict(n_couplings=4, hidden=(128, 128)))"}},
    ),
    "hiql": (
        {**_HIER, "policy_kwargs": _hier_kwargs("dict(hidden=(512, 512, 512))")},
        {env: {"subgoal_steps": 10 if env in ("cube-single-play-v0", "scene-play-v0") else 25} for env in ENVS},
        {"cpu": {**_CPU, "policy_kwargs": _cpu_hier_kwargs("dict(hidden=(256, 256, 256))")}},
    ),
    "nfhiql": (
        {**_HIER, "policy_kwargs": _hier_kwargs("dict(n_couplings=4, hidden=(256, 256))")},
        {env: {"subgoal_steps": 10 if env in ("cube-single-play-v0", "scene-play-v0") else 25} for env in ENVS},
        {"cpu": {**_CPU, "policy_kwargs": _cpu_hier_kwargs("dict(n_couplings=4, hidden=(128, 128))")},
         "authors": _AUTHORS},
    ),
    # 0.7.0: OGBench's gcivl, laid out as gciql.yml (its value settings, expectile 0.9 and alpha 10).
    "gcivl": (
        {**_COMMON, **_VALUE, "expectile": 0.9, "alpha": 10.0,
         "policy_kwargs": "dict(value_hidden=(512, 512, 512), actor_kwargs=dict(hidden=(512, 512, 512)))"},
        {},
        {"cpu": {**_CPU, "policy_kwargs":
                 "dict(value_hidden=(256, 256, 256), actor_kwargs=dict(hidden=(256, 256, 256)))"}},
    ),
}
# The algorithms added after 0.4.0, by release: their files never had a 0.4.0 resolution, so they stay out of the
# pinned digest below (which must not change).
_ADDED_AFTER_040 = {"gcivl": "0.7.0"}

_PRESET_ENVS = {
    "cpu": ("pointmaze-medium-navigate-v0", "pointmaze-large-navigate-v0"),
    "authors": ("antmaze-medium-navigate-v0", "cube-single-play-v0"),
}


def expected_resolutions(algo: str) -> dict[str, dict[str, Any]]:
    """``key -> resolved entry`` for every key of the 0.4.0 file of ``algo`` (and an unlisted env id)."""
    default, per_env, presets = _FILES[algo]
    out = {"default": dict(default), UNLISTED: dict(default)}
    for env in ENVS:
        out[env] = {**default, **per_env.get(env, {})}
    for preset, changes in presets.items():
        for env in _PRESET_ENVS[preset]:
            out[f"{env}@{preset}"] = {**out[env], **changes}
    return out


# sha256 of the resolutions that the 0.4.0 reader itself gave on the 0.4.0 files (computed with that reader before
# the files moved to anchors): it pins the table above to what users were getting, not to what we retyped.
RESOLUTIONS_SHA256 = "c25934b07270de45cd85c8dca271cdb5319e3603c0b2811a8474ac4d2d6c1b6d"


def _digest() -> str:
    pinned = sorted(set(_FILES) - set(_ADDED_AFTER_040))
    table = {f"{algo}:{key}": raw for algo in pinned for key, raw in expected_resolutions(algo).items()}
    return hashlib.sha256(json.dumps(table, sort_keys=True).encode()).hexdigest()


def test_expected_table_is_the_old_readers_output() -> None:
    assert set(_FILES) <= set(ALGO_PATHS), "an algorithm with a history left the registry"
    assert _digest() == RESOLUTIONS_SHA256


# An algorithm added later needs no history here: its file only has to hold what every file holds.
MAIN = f"{ENV}@main"


@pytest.mark.parametrize("algo", sorted(ALGO_PATHS))
def test_every_registered_algorithm_has_a_complete_file(algo: str) -> None:
    """``default``, every env id of the paper's table and the CPU entries ``train`` and ``sweep`` start from
    (pointmaze-medium's, cube-single's and scene's)."""
    keys = set(_file_keys(algo))
    missing = {"default", *ENVS, f"{ENV}@cpu", MAIN, *(f"{env}@cpu" for env in MANIPULATION)} - keys
    assert not missing, f"zoo_configs/{algo}.yml lacks {sorted(missing)}"
    main = read_hyperparams(CONFIGS / f"{algo}.yml", ENV, get_algo(algo), "main").raw
    assert main["eval_episodes"] == 20, "the main job evaluates 20 episodes per task, as every other file's"


# 0.4.2: the tuned CPU entries of the two hierarchical methods (the best trial of each Optuna study in
# benchmarks/studies/tuning/) became ENV@cpu (the 0.4.0 ones were kept as ENV@cpu-v0.3 until 0.6.0). Every
# file gained pointmaze-medium's ENV@main (the main job): its ENV@cpu with 20 evaluation episodes per task, and
# for NF-HIQL 4k steps evaluated every 2k.
_TUNED_CPU: dict[str, dict[str, Any]] = {
    "hiql": {
        "n_timesteps": 20000, "batch_size": 128, "compile_losses": True, "eval_episodes": 10,
        "learning_rate": 0.000518, "expectile": 0.75, "high_alpha": 1.96, "low_alpha": 0.75, "subgoal_steps": 40,
        "policy_kwargs": "dict(value_hidden=(128, 128, 128), high_actor_kwargs=dict(hidden=(128, 128, 128)), "
                         "low_actor_kwargs=dict(hidden=(128, 128, 128)))",
    },
    "nfhiql": {
        "n_timesteps": 20000, "batch_size": 256, "compile_losses": True, "eval_episodes": 10,
        "learning_rate": 0.000346, "expectile": 0.8, "high_alpha": 0.109, "low_alpha": 1.72, "subgoal_steps": 30,
        "policy_kwargs": "dict(value_hidden=(256, 256, 256), "
                         "high_actor_kwargs=dict(n_couplings=6, hidden=(256, 256, 256), noise_std=0.0727), "
                         "low_actor_kwargs=dict(n_couplings=4, hidden=(128, 128, 128), noise_std=0.0507))",
    },
}


# 0.4.9: pointmaze-medium's NF-HIQL ENV@cpu (and so ENV@main) gained a 3x256 context encoder in the high-level
# flow (the 0.4.2 entry was kept as ENV@cpu-v0.4 until 0.6.0). pointmaze-large's ENV@cpu is the 0.4.2 one.
# NF-HIQL's ENV@main trains 3k steps (4k before), evaluated every 1.5k.
# 0.6.0: the archived presets left the files; an earlier entry is reproduced from its release tag.
_CONTEXT_ENCODER_POLICY = (
    "dict(value_hidden=(256, 256, 256), "
    "high_actor_kwargs=dict(n_couplings=6, hidden=(256, 256, 256), noise_std=0.0727, context_encoder=(256, 256, 256)), "
    "low_actor_kwargs=dict(n_couplings=4, hidden=(128, 128, 128), noise_std=0.0507))"
)


# 0.8.0: cube-single and scene gained ENV@cpu entries, the sizes of the parity study with OGBench's agents (batch
# 256, 3x256 networks, flows of 4 couplings of 2x128), 50k steps evaluated every 10k on 10 episodes per task, and
# for GCIQL OGBench's actor on those tasks (DDPG+BC, alpha 1, expectile 0.9).
MANIPULATION = ("cube-single-play-v0", "scene-play-v0")
_H = "(256, 256, 256)"
_FLOW = "dict(n_couplings=4, hidden=(128, 128))"
_MANIPULATION_CPU: dict[str, dict[str, Any]] = {
    "gcbc": {"policy_kwargs": f"dict(actor_kwargs=dict(hidden={_H}))"},
    "gciql": {"expectile": 0.9, "alpha": 1.0, "actor_loss": "ddpgbc",
              "policy_kwargs": f"dict(value_hidden={_H}, actor_kwargs=dict(hidden={_H}))"},
    "nfgciql": {"expectile": 0.9, "policy_kwargs": f"dict(value_hidden={_H}, actor_kwargs={_FLOW})"},
    "gcivl": {"policy_kwargs": f"dict(value_hidden={_H}, actor_kwargs=dict(hidden={_H}))"},
    "hiql": {"policy_kwargs": f"dict(value_hidden={_H}, high_actor_kwargs=dict(hidden={_H}), "
                              f"low_actor_kwargs=dict(hidden={_H}))"},
    # 0.10.1: the paper authors' settings, as HIQL's entries have OGBench's
    "nfhiql": {"expectile": 0.9, "high_alpha": 0.3, "low_alpha": 0.3, "subgoal_steps": 40, "subgoal_space": "state",
               "policy_kwargs": f"dict(value_hidden={_H}, high_actor_kwargs={_FLOW}, low_actor_kwargs={_FLOW})"},
}
_MANIPULATION_STEPS = {"n_timesteps": 50000, "batch_size": 256, "compile_losses": True, "eval_episodes": 10,
                       "eval_freq": 10000}


# 0.10.1: NF-HIQL's ENV@main trains 20k steps, evaluated at 10k and 20k, at the time-budget search's sizes (batch
# 128, 3x128 value, low-level flow of 6 couplings of 3x128) with ENV@cpu's high level, and averaged weights act.
_MAIN_20K = {
    "n_timesteps": 20000, "eval_freq": 10000, "eval_episodes": 20, "batch_size": 128, "learning_rate": 0.0005176,
    "expectile": 0.75, "low_alpha": 0.7502, "subgoal_steps": 40, "ema_decay": 0.999,
    "policy_kwargs": "dict(value_hidden=(128, 128, 128), high_actor_kwargs=dict(n_couplings=6, hidden=(256, 256, 256), "
                     "noise_std=0.0727, context_encoder=(256, 256, 256)), "
                     "low_actor_kwargs=dict(n_couplings=6, hidden=(128, 128, 128), noise_std=0.1044))",
}


def shipped_resolutions(algo: str) -> dict[str, dict[str, Any]]:
    """``key -> resolved entry`` of today's file: the 0.4.0 table with the tuned CPU entries of 0.4.2, the
    context encoder of 0.4.9, no archived presets (0.6.0), the manipulation CPU entries of 0.8.0, NF-HIQL's
    20k-step main job of 0.10.1 and its manipulation entries' authors' settings (0.10.1)."""
    out = expected_resolutions(algo)
    if algo in _TUNED_CPU:
        for env in _PRESET_ENVS["cpu"]:
            out[f"{env}@cpu"] = {**out[env], **_TUNED_CPU[algo]}
    if algo == "nfhiql":
        out[f"{ENV}@cpu"] = {**out[f"{ENV}@cpu"], "policy_kwargs": _CONTEXT_ENCODER_POLICY}
    main = _MAIN_20K if algo == "nfhiql" else {"eval_episodes": 20}
    out[f"{ENV}@main"] = {**out[f"{ENV}@cpu"], **main}
    for env in MANIPULATION:
        out[f"{env}@cpu"] = {**out[env], **_MANIPULATION_STEPS, **_MANIPULATION_CPU[algo]}
    return out


def _file_keys(algo: str) -> list[str]:
    return list(yaml.safe_load((CONFIGS / f"{algo}.yml").read_text()))


@pytest.mark.parametrize("algo", sorted(_FILES))
def test_shipped_files_resolve_as_before(algo: str) -> None:
    path, cls = CONFIGS / f"{algo}.yml", get_algo(algo)
    expected = shipped_resolutions(algo)
    assert sorted(_file_keys(algo)) == sorted(k for k in expected if k != UNLISTED), "entries added or removed"
    for key, raw in expected.items():
        env_id, _, preset = key.partition("@")
        hp = read_hyperparams(path, env_id, cls, preset or "reference")
        assert hp.raw == raw, key
        assert hp.entry == ("default" if key == UNLISTED else key)
        assert (hp.n_timesteps, hp.policy, hp.env_kwargs, hp.dataset) == (raw["n_timesteps"], raw["policy"], {}, None)
        kwargs = {k: v for k, v in raw.items() if k not in RESERVED_KEYS}
        kwargs["policy_kwargs"] = eval_policy_kwargs(raw["policy_kwargs"])
        assert hp.algo_kwargs == kwargs, key


@pytest.mark.parametrize("algo", sorted(ALGO_PATHS))
def test_every_entry_is_complete_for_a_plain_safe_load(algo: str) -> None:
    """What rl-zoo sees: each entry alone, every key one the algorithm or our wrapper accepts."""
    path, cls = CONFIGS / f"{algo}.yml", get_algo(algo)
    data = yaml.safe_load(path.read_text())
    allowed = constructor_keys(cls) | set(RESERVED_KEYS)
    for key, entry in data.items():
        assert is_complete_entry(entry), f"{path.name}[{key!r}] lacks n_timesteps or policy"
        assert isinstance(entry["n_timesteps"], int) and entry["n_timesteps"] >= 1, key
        assert entry["policy"] in cls.policy_aliases, key
        assert not set(entry) - allowed, f"{path.name}[{key!r}]: keys {sorted(set(entry) - allowed)}"
        eval_policy_kwargs(entry["policy_kwargs"], f"{path.name}[{key!r}]")
        # A plain load and our reader agree, so rl-zoo and `sb3-nfhiql train` run the same settings.
        env_id, _, preset = key.partition("@")
        assert read_hyperparams(path, env_id, cls, preset or "reference").raw == entry, key


def test_headers_describe_the_anchor_layout() -> None:
    for path in sorted(CONFIGS.glob("*.yml")):
        text = path.read_text()
        header = text[: text.index("\ndefault:")]
        assert "<<: *default" in header and "safe_load" in header, path.name


def _write(tmp_path: pathlib.Path, data: Any) -> pathlib.Path:
    path = tmp_path / "conf.yml"
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.mark.parametrize("algo", sorted(_FILES))
def test_files_written_the_old_way_still_merge(tmp_path: pathlib.Path, algo: str) -> None:
    """The 0.4.0 layout (entries listing only their differences) gives the same resolutions as before."""
    default, per_env, presets = _FILES[algo]
    old: dict[str, Any] = {"default": default, **{env: per_env.get(env, {}) for env in ENVS}}
    for preset, changes in presets.items():
        old.update({f"{env}@{preset}": changes for env in _PRESET_ENVS[preset]})
    path, cls = _write(tmp_path, old), get_algo(algo)
    for key, raw in expected_resolutions(algo).items():
        env_id, _, preset = key.partition("@")
        assert read_hyperparams(path, env_id, cls, preset or "reference").raw == raw, key


def test_complete_entry_stands_alone(tmp_path: pathlib.Path) -> None:
    # As in rl-zoo, a complete entry is not merged over default: a key its author left out stays out.
    path = _write(tmp_path, {
        "default": {"n_timesteps": 5, "policy": "MultiInputPolicy", "batch_size": 8, "discount": 0.9},
        ENV: {"n_timesteps": 7, "policy": "MultiInputPolicy", "tau": 0.01},
        f"{ENV}@cpu": {"tau": 0.02},
    })
    cls = get_algo("nfhiql")
    assert read_hyperparams(path, ENV, cls).raw == {"n_timesteps": 7, "policy": "MultiInputPolicy", "tau": 0.01}
    # An incomplete preset merges over its env's entry, complete or not.
    hp = read_hyperparams(path, ENV, cls, preset="cpu")
    assert hp.raw == {"n_timesteps": 7, "policy": "MultiInputPolicy", "tau": 0.02} and hp.n_timesteps == 7


def test_incomplete_entries_merge_over_default_and_env(tmp_path: pathlib.Path) -> None:
    path = _write(tmp_path, {
        "default": {"n_timesteps": 5, "policy": "MultiInputPolicy", "batch_size": 8},
        ENV: {"n_timesteps": 7, "batch_size": 64},  # no policy: still a list of differences
        f"{ENV}@cpu": {"tau": 0.02},
        f"{UNLISTED}@cpu": {"batch_size": 16},  # a preset of an env without its own entry: over default
    })
    cls = get_algo("nfhiql")
    expected = {"n_timesteps": 7, "policy": "MultiInputPolicy", "batch_size": 64, "tau": 0.02}
    assert read_hyperparams(path, ENV, cls, preset="cpu").raw == expected
    assert read_hyperparams(path, UNLISTED, cls, preset="cpu").raw == {
        "n_timesteps": 5, "policy": "MultiInputPolicy", "batch_size": 16}


def test_anchors_and_merge_keys_keep_the_key_check(tmp_path: pathlib.Path) -> None:
    path = _write(tmp_path, (
        "default: &default\n  n_timesteps: 5\n  policy: MultiInputPolicy\n"
        f"{ENV}: &env\n  <<: *default\n  batch_size: 64\n"
        f"{ENV}@cpu:\n  <<: *env\n  bacth_size: 32\n"
    ))
    cls = get_algo("nfhiql")
    assert read_hyperparams(path, ENV, cls).algo_kwargs == {"batch_size": 64}
    with pytest.raises(ValueError, match=r"bacth_size.*NFHIQL"):
        read_hyperparams(path, ENV, cls, preset="cpu")
    bad = _write(tmp_path, f"default:\n  n_timesteps: 5\n{ENV}: [1, 2]\n")
    with pytest.raises(ValueError, match=rf"\[{ENV!r}\]: expected a mapping, found list"):
        read_hyperparams(bad, ENV, cls)


def test_yaml_bombs_are_refused_before_they_expand(tmp_path) -> None:
    """A few hundred bytes of aliases hold a billion values once traversed; nesting past Python's recursion limit
    and a link to /dev/zero (read forever) are refused the same way, each in one line naming the file."""
    import os

    from sb3_nfhiql import NFHIQL
    from sb3_nfhiql.hyperparams import HyperparamsError, read_hyperparams

    bomb = 'a: &a ["x", "x", "x", "x", "x", "x", "x", "x", "x", "x"]\n'
    for prev, name in zip("abcdefgh", "bcdefghi"):
        bomb += f"{name}: &{name} [{', '.join([f'*{prev}'] * 10)}]\n"
    cases = {
        "bomb.yml": (bomb, "expected at most 1000000 values with its aliases expanded, found more"),
        "deep.yml": ("[" * 5000 + "]" * 5000, "expected YAML nested at most a few hundred levels"),
        "bad.yml": ("a: [1, 2\n", "expected valid YAML, found a parse error"),
    }
    for name, (text, message) in cases.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(HyperparamsError, match=re.escape(f"{tmp_path / name}: {message}")):
            read_hyperparams(tmp_path / name, "pointmaze-medium-navigate-v0", NFHIQL)
    os.symlink("/dev/zero", tmp_path / "zero.yml")
    with pytest.raises(HyperparamsError, match="expected a regular YAML file, found a special file"):
        read_hyperparams(tmp_path / "zero.yml", "pointmaze-medium-navigate-v0", NFHIQL)
