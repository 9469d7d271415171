"""Checkpoints that cannot run code: a plain-data manifest beside SB3's entries, and a load that never unpickles.

SB3 stores every attribute that JSON cannot hold (the policy class, the spaces, the schedules, ...) as a
cloudpickled string in the zip's ``data`` member, and ``load`` unpickles them: a tampered file runs whatever its
author wants. Our zips stay SB3 zips, and add ``manifest.json``: the same attributes encoded as plain data
(classes by allow-listed name, spaces and schedules by their parameters) and the SHA-256 of ``data``. Loading
decodes the manifest and hands every decoded value to SB3's loader as ``custom_objects``, so SB3 unpickles
nothing; the tensors are read with ``weights_only=True`` as SB3 already does.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import hashlib
import io
import json
import math
import os
import pathlib
import pickle
import re
import sys
import tempfile
import warnings
import zipfile
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.utils import ConstantSchedule, FloatSchedule, LinearSchedule

from sb3_nfhiql.common.checkpoints.checks import check_saved_values
from sb3_nfhiql.common.checkpoints.model_zips import foreign_library, load_source, written_by
from sb3_nfhiql.common.data.buffers import GoalSampling, HierarchicalGoalSampling
from sb3_nfhiql.common.policies import GoalConditionedPolicy
from sb3_nfhiql.common.utils import CheckpointError
from sb3_nfhiql.version import __version__

MANIFEST_NAME = "manifest.json"
MANIFEST_FORMAT = 1

# Classes a manifest may name, by import path. Activations and optimisers are what policy_kwargs hold.
_ACTIVATIONS = (
    "ReLU", "GELU", "SiLU", "Tanh", "ELU", "LeakyReLU", "Mish", "Sigmoid", "Softplus", "SELU", "CELU", "Identity",
    "ReLU6", "Hardtanh", "Hardswish", "PReLU", "Tanhshrink",
)
_OPTIMIZERS = ("Adam", "AdamW", "SGD", "RMSprop", "Adagrad", "Adamax", "NAdam", "RAdam", "Adadelta")
ALLOWED_CLASSES: dict[str, type] = {
    **{f"torch.nn.{name}": getattr(th.nn, name) for name in _ACTIVATIONS if hasattr(th.nn, name)},
    **{f"torch.optim.{name}": getattr(th.optim, name) for name in _OPTIMIZERS if hasattr(th.optim, name)},
}
_DATACLASSES: dict[str, type] = {cls.__name__: cls for cls in (GoalSampling, HierarchicalGoalSampling)}
# Entries that ``_setup_model`` rebuilds from others on load (SB3 makes ``lr_schedule`` from ``learning_rate``):
# one that plain data cannot describe (a user's callable) is stored as "rebuilt" rather than refused.
REBUILT_ON_LOAD = ("lr_schedule",)


class ManifestError(ValueError):
    """A value that plain data cannot describe, or a manifest that names something not allowed."""


def class_path(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


# ---- encoding ----------------------------------------------------------------------------------------------
def _float(x: float) -> Any:
    # JSON has no inf or NaN: they travel as strings.
    return x if math.isfinite(x) else {"__float__": repr(float(x))}


def encode(value: Any, policy_aliases: dict[str, type]) -> Any:
    """``value`` as JSON-able plain data; a :class:`ManifestError` for anything else.

    :param value: an attribute of a model
    :param policy_aliases: the algorithm's policy aliases (policy classes are recorded by alias)
    """
    enc = lambda v: encode(v, policy_aliases)  # noqa: E731
    if value is None or isinstance(value, (bool, str, int)):
        return value
    if isinstance(value, float):
        return _float(value)
    if isinstance(value, (np.integer, np.floating, np.bool_)):
        return enc(value.item())
    if isinstance(value, tuple):
        return {"__tuple__": [enc(v) for v in value]}
    if isinstance(value, list):
        return [enc(v) for v in value]
    if isinstance(value, collections.deque):
        return {"__deque__": [enc(v) for v in value], "maxlen": value.maxlen}
    if isinstance(value, dict):
        if not all(isinstance(k, str) for k in value):
            raise ManifestError(f"a dict with non-string keys ({sorted(map(repr, value))[:3]})")
        return {"__dict__": {k: enc(v) for k, v in value.items()}}
    if isinstance(value, slice):
        return {"__slice__": [value.start, value.stop, value.step]}
    if isinstance(value, np.ndarray) and value.dtype.kind in "biuf" and value.size <= 4096:
        return {"__ndarray__": [_float(float(v)) if value.dtype.kind == "f" else v.item() for v in value.ravel()],
                "dtype": value.dtype.str, "shape": list(value.shape)}
    if isinstance(value, spaces.Box):
        return {"__space__": "Box", "low": enc(value.low), "high": enc(value.high), "dtype": value.dtype.str}
    if isinstance(value, spaces.Dict):
        return {"__space__": "Dict", "spaces": {k: enc(s) for k, s in value.spaces.items()}}
    if isinstance(value, FloatSchedule):
        return {"__schedule__": "float", "value_schedule": enc(value.value_schedule)}
    if isinstance(value, ConstantSchedule):
        return {"__schedule__": "constant", "val": enc(value.val)}
    if isinstance(value, LinearSchedule):
        return {"__schedule__": "linear", "start": enc(value.start), "end": enc(value.end),
                "end_fraction": enc(value.end_fraction)}
    if dataclasses.is_dataclass(value) and _DATACLASSES.get(type(value).__name__) is type(value):
        fields = {f.name: enc(getattr(value, f.name)) for f in dataclasses.fields(value)}
        return {"__dataclass__": type(value).__name__, "fields": fields}
    if isinstance(value, type):
        for alias, cls in policy_aliases.items():
            if value is cls:
                return {"__policy__": alias}
        for name, cls in ALLOWED_CLASSES.items():
            if value is cls:
                return {"__class__": name}
        path = class_path(value)
        if issubclass(value, GoalConditionedPolicy):
            return {"__policy_class__": path}
        raise ManifestError(f"the class {path} (not an allow-listed activation, optimiser or policy)")
    raise ManifestError(f"a {type(value).__module__}.{type(value).__qualname__} object")


# ---- decoding ----------------------------------------------------------------------------------------------
def _scalar_dtype(value: Any, where: str) -> np.dtype:
    """A plain numeric scalar dtype (what :func:`encode` writes); a subarray dtype such as ``"(250000000,)f4"``
    would make one element a gigabyte."""
    try:
        dtype = np.dtype(value) if isinstance(value, str) else None
    except TypeError:
        dtype = None
    if dtype is None or dtype.kind not in "biuf" or dtype.shape != () or dtype.fields is not None:
        raise ManifestError(f"{where}: expected a numeric scalar dtype such as '<f4', found {value!r}")
    return dtype


def decode(data: Any, policy_aliases: dict[str, type], where: str) -> Any:
    """The value :func:`encode` wrote; a :class:`ManifestError` naming ``where`` for anything not allowed.

    Nothing is imported: a policy class given by path must already be loaded (its package imported).
    """
    dec = lambda v, w=where: decode(v, policy_aliases, w)  # noqa: E731
    if data is None or isinstance(data, (bool, str, int, float)):
        return data
    if isinstance(data, list):
        return [dec(v, f"{where}[{i}]") for i, v in enumerate(data)]
    if not isinstance(data, dict) or len(data) == 0:
        raise ManifestError(f"{where}: expected plain data, found {data!r}")
    tag = next(iter(data))
    if tag == "__float__":
        return float(data[tag])
    if tag == "__rebuilt__":
        return None
    if tag == "__tuple__":
        return tuple(dec(v) for v in data[tag])
    if tag == "__deque__":
        return collections.deque((dec(v) for v in data[tag]), maxlen=data.get("maxlen"))
    if tag == "__dict__":
        return {k: dec(v, f"{where}.{k}") for k, v in data[tag].items()}
    if tag == "__slice__":
        return slice(*data[tag])
    if tag == "__ndarray__":
        flat = [float(v["__float__"]) if isinstance(v, dict) else v for v in data[tag]]
        shape = data.get("shape")
        if not (isinstance(shape, list) and all(isinstance(n, int) and n >= 0 for n in shape)
                and math.prod(shape) == len(flat)):
            raise ManifestError(f"{where}: expected an array shape of {len(flat)} elements, found {shape!r}")
        return np.asarray(flat, dtype=_scalar_dtype(data.get("dtype"), where)).reshape(shape)
    if tag == "__space__":
        if data[tag] == "Box":
            return spaces.Box(dec(data["low"]), dec(data["high"]), dtype=_scalar_dtype(data.get("dtype"), where))
        if data[tag] == "Dict":
            return spaces.Dict({k: dec(s, f"{where}.{k}") for k, s in data["spaces"].items()})
    if tag == "__schedule__":
        kind = data[tag]
        if kind == "float":
            return FloatSchedule(dec(data["value_schedule"]))
        if kind == "constant":
            return ConstantSchedule(dec(data["val"]))
        if kind == "linear":
            return LinearSchedule(dec(data["start"]), dec(data["end"]), dec(data["end_fraction"]))
    if tag == "__dataclass__" and data[tag] in _DATACLASSES:
        return _DATACLASSES[data[tag]](**{k: dec(v, f"{where}.{k}") for k, v in data["fields"].items()})
    if tag == "__policy__" and data[tag] in policy_aliases:
        return policy_aliases[data[tag]]
    if tag == "__class__" and data[tag] in ALLOWED_CLASSES:
        return ALLOWED_CLASSES[data[tag]]
    if tag == "__policy_class__":
        return _loaded_policy_class(data[tag], where)
    raise ManifestError(f"{where}: expected an allow-listed value, found {json.dumps(data)[:200]}")


def _loaded_policy_class(path: str, where: str) -> type:
    module_name, _, name = str(path).rpartition(".")
    cls = getattr(sys.modules.get(module_name), name, None)
    if not (isinstance(cls, type) and issubclass(cls, GoalConditionedPolicy)):
        raise ManifestError(
            f"{where}: expected a policy class of an imported module, found {path!r} (import the module that "
            "defines it before loading; nothing is imported from a checkpoint)"
        )
    return cls


# ---- the manifest ------------------------------------------------------------------------------------------
def serialized_keys(data_json: dict[str, Any]) -> list[str]:
    """The entries of SB3's ``data`` that SB3 would unpickle."""
    return [k for k, v in data_json.items() if isinstance(v, dict) and ":serialized:" in v]


def build_manifest(model: Any, data_bytes: bytes, algorithm: str) -> dict[str, Any]:
    """The manifest of a model just saved: every attribute SB3 pickled, as plain data where it can be.

    :param model: the saved model
    :param data_bytes: the zip's ``data`` member, as written
    :param algorithm: the algorithm's class name
    """
    data_json = json.loads(data_bytes)
    attributes, unsafe = {}, {}
    for key in serialized_keys(data_json):
        try:
            attributes[key] = encode(getattr(model, key), type(model).policy_aliases)
        except ManifestError as e:
            if key in REBUILT_ON_LOAD:
                attributes[key] = {"__rebuilt__": True}
            else:
                unsafe[key] = str(e)
    return {
        "format": MANIFEST_FORMAT,
        "algorithm": algorithm,
        "data_sha256": hashlib.sha256(data_bytes).hexdigest(),
        "attributes": attributes,
        "unsafe": unsafe,
    }


def read_manifest(zf: zipfile.ZipFile, label: str = "") -> dict[str, Any] | None:
    if MANIFEST_NAME not in zf.namelist():
        return None
    try:
        manifest = json.loads(zf.read(MANIFEST_NAME))
    except ValueError as e:
        raise ManifestError(
            f"path {label!r}: its {MANIFEST_NAME}: expected JSON, found text that is not ({e})"
        ) from None
    if not isinstance(manifest, dict):
        raise ManifestError(
            f"path {label!r}: its {MANIFEST_NAME}: expected a JSON object, found {manifest!r:.80}"
        )
    return manifest


def parsed_data(path: str, data_bytes: bytes) -> dict[str, Any]:
    """A zip's SB3 ``data`` entry: a JSON object, or one line naming the file."""
    try:
        data = json.loads(data_bytes)
    except ValueError as e:  # JSON syntax or UTF-8
        raise ManifestError(f"path {path!r}: its 'data' entry: expected JSON, found text that is not ({e})") from None
    if not isinstance(data, dict):
        raise ManifestError(f"path {path!r}: its 'data' entry: expected a JSON object, found a {type(data).__name__}")
    return data


def checked_data(path: str, zf: zipfile.ZipFile, manifest: dict[str, Any]) -> dict[str, Any]:
    """A zip's SB3 ``data`` entry, parsed once it is known to be the one its manifest was written for.

    :raises ManifestError: ``data`` changed since the manifest was written, or is not a JSON object
    """
    data_bytes = zf.read("data")
    if hashlib.sha256(data_bytes).hexdigest() != manifest.get("data_sha256"):
        raise ManifestError(
            f"path {path!r}: its manifest and its SB3 'data' entry disagree (data was changed after the file was "
            "saved); refusing to load it"
        )
    return parsed_data(path, data_bytes)


def _decoded_entry(value: Any, policy_aliases: dict[str, type], path: str, key: str) -> Any:
    """:func:`decode` of one manifest entry; a value of the right tag but the wrong form (a Box without ``low``, a
    tuple of a number) is one line naming the file and the entry, as a wrong tag is."""
    try:
        return decode(value, policy_aliases, f"{path}: {key}")
    except ManifestError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError, IndexError, OverflowError, RecursionError) as e:
        raise ManifestError(
            f"path {path!r}: manifest entry {key!r}: expected the form sb3-nfhiql writes, found "
            f"{json.dumps(value)[:100]} ({type(e).__name__}: {e})"
        ) from None


def safe_custom_objects(
    path: str,
    data: dict[str, Any],
    manifest: dict[str, Any],
    policy_aliases: dict[str, type],
    custom_objects: dict[str, Any] | None,
) -> dict[str, Any]:
    """Every entry SB3 would unpickle, decoded from the manifest (or given by the caller), so that it unpickles none.

    :param data: the zip's ``data`` entry, from :func:`checked_data`
    :raises ManifestError: an entry has no plain-data form
    """
    given = dict(custom_objects or {})
    decoded: dict[str, Any] = {}
    attributes = manifest.get("attributes")
    if not isinstance(attributes, dict):
        raise ManifestError(f"path {path!r}: its manifest's 'attributes': expected a mapping, found {attributes!r:.80}")
    for key in serialized_keys(data):
        if key in given:
            decoded[key] = given.pop(key)
        elif key in attributes:
            decoded[key] = _decoded_entry(attributes[key], policy_aliases, path, key)
        else:
            why = manifest.get("unsafe", {}).get(key, "not in the manifest")
            raise ManifestError(
                f"path {path!r}: entry {key!r} has no plain-data form ({why}); pass custom_objects={{{key!r}: ...}}, "
                "or allow_pickle=True for a file from a source you trust"
            )
    return {**given, **decoded}

def write_checkpoint(model: Any, buffer: io.BytesIO, path: Any) -> None:
    """Add the manifest to the SB3 zip in ``buffer`` and write it out: to a file object as it is, to a path (``.zip``
    added) through a temporary file in the same folder, synced and renamed, so that a crash mid-save keeps the old
    file.

    :param model: the model SB3 saved into ``buffer``
    :param buffer: SB3's zip
    :param path: a path or a file object
    """
    with zipfile.ZipFile(buffer, "a") as zf:
        manifest = build_manifest(model, zf.read("data"), type(model).__name__)
        zf.writestr(MANIFEST_NAME, json.dumps(manifest, indent=1))
    if not isinstance(path, (str, os.PathLike)):
        path.write(buffer.getvalue())
        return
    path = pathlib.Path(path)
    if path.suffix != ".zip":
        path = path.with_suffix(".zip")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".zip.tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(buffer.getvalue())
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def open_checkpoint(
    cls: type, path: Any, custom_objects: dict[str, Any] | None, allow_pickle: bool
) -> tuple[str, io.BytesIO, dict[str, Any] | None, str, dict[str, Any] | None]:
    """Read and check a model zip before SB3's loader sees it.

    :param cls: the algorithm class ``load`` was called on
    :param path: the zip or a file object
    :param custom_objects: the caller's replacements
    :param allow_pickle: accept a zip without a manifest (SB3's unpickling)
    :return: label, the zip's bytes, the manifest (None without one), who wrote it, and the ``custom_objects`` that
        make SB3 unpickle nothing (with a manifest)
    """
    label, source = load_source(path)
    with zipfile.ZipFile(source) as zf:
        manifest = read_manifest(zf, label)
        written = written_by(zf)
        if manifest is None:
            if not allow_pickle:
                raise CheckpointError(
                    f"path {label!r}: this zip has no sb3-nfhiql manifest ({written}); loading it would unpickle "
                    "its metadata, which can run arbitrary code. If you trust its source, load it with "
                    f"{cls.__name__}.load(path, allow_pickle=True) (command line: --allow-pickle), then save it "
                    "again to get a file that loads safely"
                )
            foreign = foreign_library(zf)
            if foreign:
                raise CheckpointError(
                    f"path {label!r}: this file holds a model of another library (its policy class comes from "
                    f"{foreign}); load it with that library's load"
                )
            warnings.warn(
                f"{label}: loading with allow_pickle=True unpickles the file's metadata; this runs any code it "
                "holds: do this only for files from a source you trust",
                stacklevel=3,
            )
        else:
            if manifest.get("algorithm") != cls.__name__:
                raise CheckpointError(
                    f"path {label!r}: this file holds a {manifest.get('algorithm')} model; load it with "
                    f"{manifest.get('algorithm')}.load, not {cls.__name__}.load"
                )
            data = checked_data(label, zf, manifest)
            custom_objects = safe_custom_objects(label, data, manifest, cls.policy_aliases, custom_objects)
            check_saved_values(cls, label, zf, data, custom_objects)
    source.seek(0)
    return label, source, manifest, written, custom_objects


@contextlib.contextmanager
def load_errors_in_one_line(label: str, written: str) -> Iterator[None]:
    """SB3's loader's errors on a file, as one line naming the file. torch's own message for a ``.pth`` entry
    holding objects suggests loading it with ``weights_only=False``, which would run them: it is not repeated.

    :param label: the file
    :param written: who wrote it (from the zip), for a mismatch of networks
    """
    try:
        yield
    except pickle.UnpicklingError as e:
        named = re.search(r"Unsupported global: GLOBAL (\S+)", str(e))
        found = f"a reference to {named.group(1)}" if named else "bytes that are not a pickle of tensors"
        raise CheckpointError(
            f"path {label!r}: a .pth entry: expected tensors only, found {found[:120]}; refused (unpickling it "
            "would run code the file carries)"
        ) from None
    except RuntimeError as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        if "state_dict" in str(e):
            raise CheckpointError(
                f"path {label!r}: expected the networks of sb3-nfhiql {__version__}, found a zip written by "
                f"{written} whose parameters do not match ({first}). The layer order and initialisation changed "
                "in 0.2.0 (CHANGELOG.md): retrain, or load it with the version that wrote it."
            ) from e
        if "PytorchStreamReader" in str(e) or "zip archive" in str(e):
            raise CheckpointError(f"path {label!r}: a .pth entry: expected a torch file, found ({first})") from None
        raise


def check_policy_class(cls: type, model: Any, label: str) -> None:
    """A model unpickled from a zip without manifest must hold a policy of ``cls``."""
    expected = tuple(cls.policy_aliases.values())
    if not isinstance(model.policy, expected):
        raise CheckpointError(
            f"path {label!r}: expected a policy of {cls.__name__} ({', '.join(c.__name__ for c in expected)}), "
            f"found {type(model.policy).__name__}; load the file with the algorithm that wrote it"
        )


#: ``dataset_kwargs`` that describe the machine a model was trained on, dropped when a zip is loaded.
MACHINE_LOCAL_DATASET_KWARGS = ("cache_dir", "n_workers")


def forget_machine_local(model: Any, given: dict[str, Any]) -> None:
    """Drop what a loaded zip says about its writer's machine: where it kept files and how many processes it ran
    are not the reader's to inherit, or a zip would choose where ``learn()`` writes (the data cache, TensorBoard)
    and how many workers it starts. Values the caller gave to ``load`` (``tensorboard_log=``,
    ``dataset_kwargs=``) stay.

    :param model: the loaded model
    :param given: the keyword arguments of ``load``
    """
    kept = given.get("dataset_kwargs") or {}
    model.dataset_kwargs = dict(model.dataset_kwargs or {})  # None, as the constructor takes it, is {}
    for key in MACHINE_LOCAL_DATASET_KWARGS:
        if key not in kept:
            model.dataset_kwargs.pop(key, None)
    if "tensorboard_log" not in given:
        model.tensorboard_log = None
