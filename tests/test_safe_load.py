"""Loading never runs code from a file: model zips (manifest, no unpickling), NumPy exports, datasets, YAML."""

from __future__ import annotations

import base64
import hashlib
import json
import pathlib
import zipfile

import cloudpickle
import numpy as np
import pytest
import torch as th

from sb3_nfhiql import HIQL, NFHIQL, DatasetError, load_dataset
from sb3_nfhiql.common.checkpoints.save_util import MANIFEST_NAME, ManifestError, decode, encode
from sb3_nfhiql.common.utils import CheckpointError
from sb3_nfhiql.deploy import NumpyPolicy
from sb3_nfhiql.hyperparams import HyperparamsError, eval_policy_kwargs, read_hyperparams

from conftest import point_dataset, small_model


class Payload:
    """Unpickling this writes a marker file: the proof that a load ran the file's code."""

    def __init__(self, marker: pathlib.Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('ran')",))


def serialized(obj: object) -> dict:
    return {":type:": "<class 'type'>", ":serialized:": base64.b64encode(cloudpickle.dumps(obj)).decode()}


def rewrite(src: pathlib.Path, dst: pathlib.Path, data_edit=None, manifest_edit=None, drop_manifest=False) -> None:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        data = json.loads(zin.read("data"))
        manifest = json.loads(zin.read(MANIFEST_NAME))
        if data_edit:
            data_edit(data)
        data_bytes = json.dumps(data).encode()
        if manifest_edit:
            manifest_edit(manifest, data_bytes)
        for item in zin.infolist():
            if item.filename == "data":
                zout.writestr(item, data_bytes)
            elif item.filename == MANIFEST_NAME:
                if not drop_manifest:
                    zout.writestr(item, json.dumps(manifest))
            else:
                zout.writestr(item, zin.read(item.filename))


@pytest.fixture(scope="module")
def saved(tmp_path_factory) -> pathlib.Path:
    path = tmp_path_factory.mktemp("zips") / "model.zip"
    small_model(point_dataset(num_episodes=4)).learn(3).save(path)
    return path


ENTRIES = ["policy_class", "observation_space", "action_space", "lr_schedule", "sampling", "added_key"]


@pytest.mark.parametrize("entry", ENTRIES)
def test_payload_in_data_does_not_run(saved, tmp_path, entry) -> None:
    marker = tmp_path / "marker"
    bad = tmp_path / "bad.zip"
    rewrite(saved, bad, data_edit=lambda d: d.__setitem__(entry, serialized(Payload(marker))))
    with pytest.raises(ManifestError, match="manifest and its SB3 'data' entry disagree"):
        NFHIQL.load(bad)
    assert not marker.exists()


def test_payload_with_a_forged_manifest_does_not_run(saved, tmp_path) -> None:
    """An author who also rewrites the manifest's hash still cannot make load unpickle: the entry has no plain form."""
    marker = tmp_path / "marker"
    bad = tmp_path / "bad.zip"

    def forge(manifest: dict, data_bytes: bytes) -> None:
        manifest["data_sha256"] = hashlib.sha256(data_bytes).hexdigest()

    rewrite(saved, bad, data_edit=lambda d: d.__setitem__("evil", serialized(Payload(marker))), manifest_edit=forge)
    with pytest.raises(ManifestError, match="entry 'evil' has no plain-data form"):
        NFHIQL.load(bad)
    assert not marker.exists()

    def forge_policy(manifest: dict, data_bytes: bytes) -> None:
        forge(manifest, data_bytes)
        manifest["attributes"]["policy_class"] = {"__policy_class__": "os.system"}

    rewrite(saved, bad, manifest_edit=forge_policy)
    with pytest.raises(ManifestError, match="expected a policy class of an imported module, found 'os.system'"):
        NFHIQL.load(bad)


def test_manifest_names_only_allow_listed_classes() -> None:
    with pytest.raises(ManifestError, match="allow-listed"):
        decode({"__class__": "os.system"}, {}, "policy_kwargs")
    with pytest.raises(ManifestError, match="builtin_function_or_method object"):
        encode(eval, {})
    value = {"activation": th.nn.ReLU, "optimizer_class": th.optim.AdamW, "hidden": (8, 8), "low": np.float32(-np.inf)}
    assert decode(encode(value, {}), {}, "x") == {"activation": th.nn.ReLU, "optimizer_class": th.optim.AdamW,
                                                  "hidden": (8, 8), "low": -np.inf}


def test_zip_without_manifest_needs_allow_pickle(saved, tmp_path) -> None:
    old = tmp_path / "old.zip"
    rewrite(saved, old, drop_manifest=True)
    with pytest.raises(CheckpointError, match=r"old.zip.*no sb3-nfhiql manifest.*allow_pickle=True.*--allow-pickle"):
        NFHIQL.load(old)
    with pytest.warns(UserWarning, match="only for files from a source you trust"):
        model = NFHIQL.load(old, allow_pickle=True)
    reference = NFHIQL.load(saved)
    for a, b in zip(model.policy.state_dict().values(), reference.policy.state_dict().values()):
        assert th.equal(a, b)
    model.save(tmp_path / "resaved.zip")  # a re-save is safe to load
    NFHIQL.load(tmp_path / "resaved.zip")


def test_wrong_class_is_named(saved) -> None:
    with pytest.raises(CheckpointError, match="this file holds a NFHIQL model; load it with NFHIQL.load, not HIQL"):
        HIQL.load(saved)


def test_safe_load_keeps_every_attribute(saved, tmp_path) -> None:
    """The manifest path gives what SB3's unpickling gave: same spaces, sampling, schedule and counters."""
    safe = NFHIQL.load(saved)
    rewrite(saved, tmp_path / "pickled.zip", drop_manifest=True)
    with pytest.warns(UserWarning):
        pickled = NFHIQL.load(tmp_path / "pickled.zip", allow_pickle=True)
    for key in ("observation_space", "action_space", "sampling", "num_timesteps", "_n_updates", "policy_kwargs"):
        assert getattr(safe, key) == getattr(pickled, key), key
    assert safe.lr_schedule(0.3) == pickled.lr_schedule(0.3)
    assert type(safe.policy) is type(pickled.policy)


def test_a_zip_does_not_choose_where_learn_writes_or_how_many_workers_it_starts(tmp_path) -> None:
    """The writer's data cache, worker count and TensorBoard folder stay with the writer; what the caller gives
    to load is used."""
    model = small_model(point_dataset(num_episodes=4))
    model.dataset_kwargs = {"cache_dir": "/somewhere/else", "n_workers": 512, "fraction": 0.5}
    model.tensorboard_log = "/somewhere/else/tb"
    model.save(tmp_path / "m.zip")
    loaded = NFHIQL.load(tmp_path / "m.zip")
    assert loaded.dataset_kwargs == {"fraction": 0.5} and loaded.tensorboard_log is None
    mine = {"cache_dir": str(tmp_path / "cache"), "n_workers": 2}
    chosen = NFHIQL.load(tmp_path / "m.zip", dataset_kwargs=mine, tensorboard_log=str(tmp_path / "tb"))
    assert chosen.dataset_kwargs == mine and chosen.tensorboard_log == str(tmp_path / "tb")


def test_callable_schedule_needs_custom_objects(tmp_path) -> None:
    model = small_model(point_dataset(num_episodes=4), learning_rate=lambda progress: 1e-3 * progress)
    model.save(tmp_path / "m.zip")
    with pytest.raises(ManifestError, match="'learning_rate' has no plain-data form.*custom_objects"):
        NFHIQL.load(tmp_path / "m.zip")
    loaded = NFHIQL.load(tmp_path / "m.zip", custom_objects={"learning_rate": lambda progress: 1e-3 * progress})
    assert loaded.lr_schedule(0.5) == pytest.approx(5e-4)


def test_yaml_policy_kwargs_cannot_run_code(tmp_path) -> None:
    marker = tmp_path / "marker"
    text = f"dict(value_hidden=(8,), x=__import__('os').system('touch {marker}'))"
    with pytest.raises(HyperparamsError, match="__import__"):
        eval_policy_kwargs(text)
    conf = tmp_path / "evil.yml"
    conf.write_text(f'pointmaze-medium-navigate-v0:\n  policy_kwargs: "{text}"\n')
    with pytest.raises(HyperparamsError, match="allow-listed names"):
        read_hyperparams(conf, "pointmaze-medium-navigate-v0", NFHIQL)
    assert not marker.exists()
    conf.write_text("pointmaze-medium-navigate-v0: !!python/object/apply:os.system ['true']\n")
    with pytest.raises(HyperparamsError, match="valid YAML"):
        read_hyperparams(conf, "pointmaze-medium-navigate-v0", NFHIQL)


def test_npz_with_object_arrays_is_refused(tmp_path) -> None:
    ds = point_dataset(num_episodes=2, length=11)
    path = tmp_path / "objects.npz"
    observations = np.empty(len(ds.observations), dtype=object)
    observations[:] = list(ds.observations)
    np.savez(path, observations=observations, actions=ds.actions, terminals=ds.terminals)
    with pytest.raises((DatasetError, ValueError), match="(?i)object|pickle"):
        load_dataset(path)
    export = tmp_path / "policy.npz"
    np.savez(export, __spec__=np.frombuffer(b"{}", np.uint8), w=observations)
    with pytest.raises(ValueError):
        NumpyPolicy(export)


def _first_ndarray(node):
    """The first encoded array of a manifest (a Box's bounds), to forge."""
    if isinstance(node, dict):
        if "__ndarray__" in node:
            return node
        children = node.values()
    elif isinstance(node, list):
        children = node
    else:
        return None
    for child in children:
        found = _first_ndarray(child)
        if found is not None:
            return found
    return None


@pytest.mark.parametrize("dtype", ["(250000000,)f4", "O", "U10", 7])
def test_manifest_dtype_must_be_a_numeric_scalar(saved, tmp_path, dtype) -> None:
    """A subarray dtype makes each element a gigabyte (a 74 kB zip kept 3.2 GB): refused before any allocation."""
    forged = tmp_path / "forged.zip"

    def edit(manifest, data_bytes):
        _first_ndarray(manifest["attributes"])["dtype"] = dtype
        manifest["data_sha256"] = hashlib.sha256(data_bytes).hexdigest()

    rewrite(saved, forged, manifest_edit=edit)
    with pytest.raises(ValueError, match=r"expected a numeric scalar dtype such as '<f4', found"):
        NFHIQL.load(forged)


def test_manifest_array_shape_must_match_its_elements(saved, tmp_path) -> None:
    forged = tmp_path / "forged.zip"

    def edit(manifest, data_bytes):
        _first_ndarray(manifest["attributes"])["shape"] = [10**9]
        manifest["data_sha256"] = hashlib.sha256(data_bytes).hexdigest()

    rewrite(saved, forged, manifest_edit=edit)
    with pytest.raises(ValueError, match=r"expected an array shape of \d+ elements, found \[1000000000\]"):
        NFHIQL.load(forged)


def _recompress(src: pathlib.Path, dst: pathlib.Path, member: str, method: int) -> None:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            zout.writestr(item.filename, zin.read(item.filename),
                          compress_type=method if item.filename == member else item.compress_type)


@pytest.mark.parametrize("member", ["system_info.txt", "policy.pth"])
def test_zip_member_of_another_compression_is_never_decompressed(saved, tmp_path, member) -> None:
    """bzip2 members (CPython inflates one in a single call: 2.2 GB from 78 kB) are refused from the directory."""
    forged = tmp_path / "bzip2.zip"
    _recompress(saved, forged, member, zipfile.ZIP_BZIP2)
    with pytest.raises(CheckpointError, match=rf"member '{member}': expected stored or deflated data, found "
                                              "compression method 12"):
        NFHIQL.load(forged)


def test_archive_limits(saved, tmp_path, monkeypatch) -> None:
    """The declared total has a bound a user can raise; a deflate ratio above deflate's own bound is a forgery."""
    from sb3_nfhiql.common.archives import MAX_ARCHIVE_BYTES_ENV, check_zip_members

    monkeypatch.setenv(MAX_ARCHIVE_BYTES_ENV, "1000")
    with pytest.raises(CheckpointError, match=rf"expected at most 1000 uncompressed bytes \({MAX_ARCHIVE_BYTES_ENV} "
                                              r"raises the bound\), found \d+ declared"):
        NFHIQL.load(saved)
    monkeypatch.setenv(MAX_ARCHIVE_BYTES_ENV, "lots")
    with pytest.raises(ValueError, match=rf"{MAX_ARCHIVE_BYTES_ENV}: expected a number of bytes >= 1, found 'lots'"):
        NFHIQL.load(saved)
    monkeypatch.delenv(MAX_ARCHIVE_BYTES_ENV)
    assert NFHIQL.load(saved).num_timesteps == 3

    class Forged:
        def infolist(self):
            info = zipfile.ZipInfo("data")
            info.compress_type, info.compress_size, info.file_size = zipfile.ZIP_DEFLATED, 78_000, 2_200_000_000
            return [info]

    with pytest.raises(ValueError, match=r"member 'data': expected at most 1100x deflate expansion, found "
                                         r"2200000000 bytes declared from 78000"):
        check_zip_members(Forged(), "bomb.zip")


def test_npz_member_of_another_compression_is_refused(tmp_path) -> None:
    from sb3_nfhiql.common.data.dataset import DatasetError
    from sb3_nfhiql.formats import save_npz

    plain, forged = tmp_path / "plain.npz", tmp_path / "bzip2.npz"
    save_npz(point_dataset(num_episodes=2), plain)
    _recompress(plain, forged, "observations.npy", zipfile.ZIP_BZIP2)
    with pytest.raises(DatasetError, match=r"member 'observations.npy': expected stored or deflated data"):
        load_dataset(forged)
    assert load_dataset(plain).num_rows > 0
