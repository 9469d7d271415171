"""A model zip's values get the checks of the arguments they become, before anything is built or allocated.

Every refusal is one line that names the file and the entry; no value of a zip ends in a traceback from deep
inside SB3, torch or ``learn``.
"""

from __future__ import annotations

import hashlib
import json
import pathlib
import time
import zipfile

import pytest
from test_safe_load import rewrite

from sb3_nfhiql import NFHIQL
from sb3_nfhiql.common.checkpoints.checks import BOOKKEEPING, constructor_arguments
from sb3_nfhiql.common.checkpoints.save_util import MANIFEST_NAME
from sb3_nfhiql.common.utils import NonFiniteError

from conftest import point_dataset, small_model

GARBAGE = ["x", -1, None, [1, 2], 10**30]


def forge(manifest: dict, data_bytes: bytes) -> None:
    """What a hostile author does after editing ``data``: rewrite the manifest's hash to match."""
    manifest["data_sha256"] = hashlib.sha256(data_bytes).hexdigest()


@pytest.fixture(scope="module")
def saved(tmp_path_factory) -> pathlib.Path:
    path = tmp_path_factory.mktemp("zips") / "model.zip"
    small_model(point_dataset(num_episodes=4)).learn(2).save(path)
    return path


@pytest.fixture(scope="module")
def plain_keys(saved) -> list[str]:
    data = json.loads(zipfile.ZipFile(saved).read("data"))
    return [k for k, v in data.items() if not (isinstance(v, dict) and ":serialized:" in v)]


def refused_in_one_line(path: pathlib.Path) -> str | None:
    """The message of a refusal (None when the zip loads)."""
    try:
        NFHIQL.load(path)
    except ValueError as e:
        message = str(e)
        assert path.name in message and "\n" not in message, message
        return message
    return None


def test_every_saved_value_is_checked_or_harmless(saved, plain_keys, tmp_path) -> None:
    """For every plain entry of ``data`` and a set of wrong values: a one-line refusal naming the file, or a model
    that loads and trains (its value was harmless). Never an error from inside SB3 or torch."""
    dataset = point_dataset(num_episodes=4)
    bad = tmp_path / "bad.zip"
    loaded = 0
    for key in plain_keys:
        for value in GARBAGE:
            rewrite(saved, bad, data_edit=lambda d, k=key, v=value: d.__setitem__(k, v), manifest_edit=forge)
            if refused_in_one_line(bad) is not None:
                continue
            loaded += 1
            model = NFHIQL.load(bad, dataset=dataset)
            try:
                model.learn(1)
            except NonFiniteError:  # our own one-line error: a huge learning rate is a legal, hopeless value
                pass
    assert loaded < len(plain_keys) * len(GARBAGE) / 4  # most wrong values are wrong


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("batch_size", -1, r"batch_size: expected an integer in \[1, "),
        ("batch_size", "x", "batch_size: expected an integer"),
        ("discount", 1.5, r"discount: expected a value in \(0, 1\), found 1.5"),
        ("tau", [1, 2], r"tau: expected a value in \(0, 1\)"),
        ("high_alpha", 10**30, r"high_alpha: expected a value in \[0, 1e9\]"),
        ("rep_dim", -1, r"rep_dim: expected an integer in \[1, 4096\]"),
        ("subgoal_space", "x", "subgoal_space: expected one of"),
        ("subgoal_steps", 10**9, r"subgoal_steps: expected an integer in \[1, 100000\]"),
        ("matmul_precision", 3, "matmul_precision: expected None or one of"),
        ("precision", "fp8", "precision: expected one of"),
        ("seed", "x", r"seed: expected None or an integer in \[0, 2\*\*32\)"),
        ("learning_rate", "x", "learning_rate: expected a value >= 0 or a schedule"),
        ("policy_kwargs", "x", "policy_kwargs: expected None or a dict"),
        ("policy_kwargs", {"a": 1}, "do not build NFHIQL's networks .*unexpected keyword argument 'a'"),
        ("num_timesteps", -5, "entry 'num_timesteps': expected an integer >= 0, found -5"),
        ("use_sde", True, "entry 'use_sde': expected False"),
        ("dataset", "/somewhere/data.npz", "entry 'dataset' is not a value NFHIQL saves"),
        ("policy", "x", "entry 'policy' is not a value NFHIQL saves"),
    ],
)
def test_wrong_value_is_named(saved, tmp_path, key, value, match) -> None:
    bad = tmp_path / "bad.zip"
    rewrite(saved, bad, data_edit=lambda d: d.__setitem__(key, value), manifest_edit=forge)
    with pytest.raises(ValueError, match=match) as info:
        NFHIQL.load(bad)
    assert "bad.zip" in str(info.value)


def test_networks_larger_than_the_weights_are_never_allocated(saved, tmp_path) -> None:
    """A 100 kB zip asking for 3x50,000-wide value networks (~40 GB) is refused by their size on the meta device."""
    bad = tmp_path / "bad.zip"

    def huge(data: dict) -> None:
        data["policy_kwargs"] = {**data["policy_kwargs"], "value_hidden": [50_000, 50_000, 50_000]}

    rewrite(saved, bad, data_edit=huge, manifest_edit=forge)
    start = time.perf_counter()
    with pytest.raises(ValueError, match=r"declare networks of [\d,]+ values .* more than its policy.pth holds"):
        NFHIQL.load(bad)
    assert time.perf_counter() - start < 10  # nothing of that size was built


@pytest.mark.parametrize(
    ("attribute", "value", "match"),
    [
        ("observation_space", {"__space__": "Box"}, "manifest entry 'observation_space': expected the form"),
        ("observation_space", {"__space__": "Box", "low": 0, "high": 1, "dtype": "<f4"}, "expected a Dict space"),
        ("action_space", {"__tuple__": 5}, "manifest entry 'action_space': expected the form"),
        ("lr_schedule", {"__schedule__": "constant"}, "manifest entry 'lr_schedule'"),
        ("sampling", {"__dict__": []}, "manifest entry 'sampling'"),
        ("sampling", "x", "entry 'sampling': expected a HierarchicalGoalSampling"),
        ("policy_class", 5, "entry 'policy_class': expected a policy class of NFHIQL"),
        ("ep_info_buffer", {"__deque__": 3}, "manifest entry 'ep_info_buffer'"),
    ],
)
def test_malformed_manifest_entry_is_named(saved, tmp_path, attribute, value, match) -> None:
    bad = tmp_path / "bad.zip"

    def edit(manifest: dict, data_bytes: bytes) -> None:
        forge(manifest, data_bytes)
        manifest["attributes"][attribute] = value

    rewrite(saved, bad, manifest_edit=edit)
    with pytest.raises(ValueError, match=match) as info:
        NFHIQL.load(bad)
    assert "bad.zip" in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize(("member", "text", "match"), [
    (MANIFEST_NAME, b"{not json", "manifest.json: expected JSON"),
    (MANIFEST_NAME, b"[1, 2]", "manifest.json: expected a JSON object"),
    ("data", b"[1, 2]", "(manifest and its SB3 'data' entry disagree|'data' entry: expected a JSON object)"),
])
def test_unreadable_entries_are_named(saved, tmp_path, member, text, match) -> None:
    bad = tmp_path / "bad.zip"
    with zipfile.ZipFile(saved) as zin, zipfile.ZipFile(bad, "w") as zout:
        for item in zin.infolist():
            zout.writestr(item, text if item.filename == member else zin.read(item.filename))
    with pytest.raises(ValueError, match=match):
        NFHIQL.load(bad)


def test_bookkeeping_and_arguments_cover_what_every_algorithm_saves(tmp_path) -> None:
    """A new saved attribute must join the checks (else every zip that has it is refused at load)."""
    from sb3_nfhiql.algos import ALGO_PATHS, get_algo

    dataset = point_dataset(num_episodes=4)
    for name in ALGO_PATHS:
        cls = get_algo(name)
        model = cls("MultiInputPolicy", dataset=dataset, batch_size=8)
        model.save(tmp_path / f"{name}.zip")
        data = json.loads(zipfile.ZipFile(tmp_path / f"{name}.zip").read("data"))
        manifest = json.loads(zipfile.ZipFile(tmp_path / f"{name}.zip").read(MANIFEST_NAME))
        unchecked = set(data) - constructor_arguments(cls) - set(BOOKKEEPING) - set(manifest["attributes"])
        assert not unchecked, f"{name}: {sorted(unchecked)}"
        cls.load(tmp_path / f"{name}.zip")


@pytest.mark.parametrize("member", ["policy.optimizer.pth", "pytorch_variables.pth"])
@pytest.mark.parametrize("kind", ["payload", "garbage"])
def test_pth_entry_with_objects_is_one_line_that_never_suggests_unpickling(saved, tmp_path, member, kind) -> None:
    """torch's own message for such an entry suggests ``weights_only=False`` (which would run the payload)."""
    import io

    import torch as th
    from test_safe_load import Payload

    marker = tmp_path / "marker"
    buffer = io.BytesIO()
    th.save({"x": Payload(marker)}, buffer)
    content = buffer.getvalue() if kind == "payload" else b"garbage" * 100
    bad = tmp_path / "bad.zip"
    with zipfile.ZipFile(saved) as zin, zipfile.ZipFile(bad, "w") as zout:
        for item in zin.infolist():
            zout.writestr(item, content if item.filename == member else zin.read(item.filename))
    expected = "a reference to exec" if kind == "payload" else "bytes that are not a pickle of tensors"
    with pytest.raises(ValueError, match=rf"a \.pth entry: expected tensors only, found {expected}") as info:
        NFHIQL.load(bad)
    message = str(info.value)
    assert "weights_only" not in message and "safe_globals" not in message and "\n" not in message
    assert not marker.exists()


@pytest.mark.parametrize("value", ["x", [1, 2], None, 10**30])
def test_every_constructor_argument_is_checked_or_harmless(value) -> None:
    """The checks a zip's values go through are the constructor's: for every argument of every registered
    algorithm, a wrong value is refused naming the argument, or is harmless (the model trains a step)."""
    import inspect

    from sb3_nfhiql.algos import ALGO_PATHS, get_algo

    dataset = point_dataset(num_episodes=4)
    skip = {"self", "policy", "env", "dataset", "device", "_init_setup_model", "tensorboard_log"}
    for name in ALGO_PATHS:
        cls = get_algo(name)
        for key in sorted(set(inspect.signature(cls.__init__).parameters) - skip):
            try:
                model = cls("MultiInputPolicy", dataset=dataset, **{"batch_size": 8, key: value})
            except (ValueError, TypeError) as e:
                message = str(e)
                names = {key, *(key.split("_p_")[:1] if "_p_" in key else [])}
                assert any(n in message for n in names) and "\n" not in message, (name, key, message)
                continue
            try:
                model.learn(1)
            except NonFiniteError:
                pass


def test_averaged_weights_and_ema_decay_must_agree(saved, tmp_path) -> None:
    """``ema_decay`` says whether the zip holds ``averaged_policy.pth``; a zip where they disagree is refused in one
    line before SB3's loader fails on the missing (or extra) state dict."""
    claims = tmp_path / "claims.zip"
    rewrite(saved, claims, data_edit=lambda d: d.__setitem__("ema_decay", 0.99), manifest_edit=forge)
    assert "entry 'ema_decay' is 0.99, so expected an averaged_policy.pth, found none" in refused_in_one_line(claims)
    averaged = tmp_path / "averaged.zip"
    small_model(point_dataset(num_episodes=4), ema_decay=0.9).learn(2).save(averaged)
    stripped = tmp_path / "stripped.zip"
    with zipfile.ZipFile(averaged) as zin, zipfile.ZipFile(stripped, "w") as zout:
        for item in zin.infolist():
            if item.filename != "averaged_policy.pth":
                zout.writestr(item, zin.read(item.filename))
    assert "expected an averaged_policy.pth, found none" in refused_in_one_line(stripped)
    extra = tmp_path / "extra.zip"
    with zipfile.ZipFile(saved) as zin, zipfile.ZipFile(averaged) as za, zipfile.ZipFile(extra, "w") as zout:
        for item in zin.infolist():
            zout.writestr(item, zin.read(item.filename))
        zout.writestr("averaged_policy.pth", za.read("averaged_policy.pth"))
    assert "entry 'ema_decay' is None, so expected no averaged_policy.pth, found one" in refused_in_one_line(extra)
    assert NFHIQL.load(averaged).averaged_policy is not None
