"""What a model zip may set on a model, checked before SB3's loader sets any of it.

SB3's ``load`` writes every entry of a zip's ``data`` into the model's ``__dict__`` and builds the networks from
the saved ``policy_kwargs``. A hostile zip could then set any attribute (``dataset``: a path ``learn`` would read),
give values the constructor refuses (``batch_size=-1`` fails deep inside ``learn``), or ask for networks far
larger than the weights it holds (a 6 GB allocation from a 100 kB file). Here each entry is one of three kinds,
and each kind has its check:

- a constructor argument: the algorithm's own constructor runs on the saved values (nothing is built), so a value
  from a file gets exactly the checks of the argument it becomes;
- SB3's bookkeeping (step counters, the statistics window, ...): a plain value of the expected form;
- an object the manifest rebuilt (spaces, schedule, goal sampling, policy class): the type the algorithm needs.

Anything else is refused. Finally the policy is built on PyTorch's ``meta`` device (shapes only, no memory) and
its weights' size is compared with the bytes the zip's ``policy.pth`` really holds.
"""

from __future__ import annotations

import collections
import inspect
import math
import zipfile
from typing import Any

import torch as th
from gymnasium import spaces

from sb3_nfhiql.common.nn.precision import check_precision
from sb3_nfhiql.common.utils import CheckpointError, is_integer, is_real

_INT = (lambda v: is_integer(v) and 0 <= v < 2**63, "an integer >= 0")
_REAL = (lambda v: is_real(v) and math.isfinite(v), "a finite number")
_NONE = (lambda v: v is None, "None (nothing is saved there offline)")

#: SB3's bookkeeping in ``data``, none of it a constructor argument: the form each must have.
BOOKKEEPING: dict[str, tuple[Any, str]] = {
    "num_timesteps": _INT,
    "_total_timesteps": _INT,
    "_num_timesteps_at_start": _INT,
    "_episode_num": _INT,
    "_n_updates": _INT,
    "start_time": _REAL,
    "_current_progress_remaining": _REAL,
    "_stats_window_size": (lambda v: _INT[0](v) and 1 <= v <= 1_000_000, "an integer in [1, 1000000]"),
    "n_envs": (lambda v: _INT[0](v) and 1 <= v <= 4096, "an integer in [1, 4096]"),
    "use_sde": (lambda v: v is False, "False (no algorithm here uses gSDE)"),
    "sde_sample_freq": (is_integer, "an integer"),
    "action_noise": _NONE,
    "_last_obs": _NONE,
    "_last_episode_starts": _NONE,
    "_last_original_obs": _NONE,
    "ep_info_buffer": (lambda v: v is None, "None before learn() (a deque after it, rebuilt by the manifest)"),
    "ep_success_buffer": (lambda v: v is None, "None before learn() (a deque after it, rebuilt by the manifest)"),
    "package_version": (lambda v: isinstance(v, str) and len(v) <= 64, "a version string"),
    "dataset_source": (lambda v: v is None or (isinstance(v, str) and len(v) <= 4096), "None or a path or a name"),
}

#: Constructor arguments that are not hyperparameters of the saved model.
NOT_SAVED = {"self", "policy", "env", "dataset", "device", "_init_setup_model"}


def constructor_arguments(cls: type) -> set[str]:
    """The names of ``cls.__init__``'s arguments that a zip may carry."""
    return set(inspect.signature(cls.__init__).parameters) - NOT_SAVED


def _first_line(error: BaseException) -> str:
    text = str(error).strip().splitlines()
    return text[0] if text else type(error).__name__


def check_saved_values(
    cls: type, label: str, zf: zipfile.ZipFile, data: dict[str, Any], rebuilt: dict[str, Any]
) -> None:
    """Refuse a zip whose values ``cls`` would not accept, with one line naming the file and the entry.

    :param cls: the algorithm ``load`` was called on
    :param label: the file's name, for the messages
    :param zf: the zip (for the size of ``policy.pth``)
    :param data: the zip's ``data`` entry, parsed
    :param rebuilt: the entries rebuilt from the manifest or given as ``custom_objects``
    :raises CheckpointError: the first value that is not what ``cls`` saves
    """
    where = f"path {label!r}"
    arguments = constructor_arguments(cls)
    for key, value in data.items():
        if key in rebuilt:
            continue
        if key in BOOKKEEPING:
            ok, expected = BOOKKEEPING[key]
            if not ok(value):
                raise CheckpointError(f"{where}: entry {key!r}: expected {expected}, found {value!r:.100}")
        elif key not in arguments:
            raise CheckpointError(
                f"{where}: entry {key!r} is not a value {cls.__name__} saves (a constructor argument or SB3's "
                "bookkeeping); refusing to set it on the model"
            )
    probe = _constructed(cls, where, {k: rebuilt.get(k, data[k]) for k in arguments if k in data or k in rebuilt},
                         rebuilt.get("policy_class"))
    _check_rebuilt(cls, where, rebuilt, probe)
    _check_network_size(where, zf, probe, rebuilt)


def _constructed(cls: type, where: str, values: dict[str, Any], policy_class: Any) -> Any:
    """``cls`` constructed from the saved arguments without building anything: its own checks on each value."""
    precision = values.pop("precision", "fp32")
    try:
        check_precision(precision)  # the value; the hardware is asked at learn(), a zip may move between machines
        probe = cls(policy=policy_class, env=None, dataset=None, device="cpu", _init_setup_model=False, **values)
        probe._setup_lr_schedule()
        probe.precision = precision
    except (ValueError, TypeError, AssertionError) as e:
        raise CheckpointError(f"{where}: {_first_line(e)}") from None
    return probe


def _check_rebuilt(cls: type, where: str, rebuilt: dict[str, Any], probe: Any) -> None:
    aliases = tuple(cls.policy_aliases.values())
    expected = {
        "policy_class": (lambda v: isinstance(v, type) and issubclass(v, aliases),
                         f"a policy class of {cls.__name__}"),
        "observation_space": (lambda v: isinstance(v, spaces.Dict) and all(
            isinstance(s, spaces.Box) for s in v.spaces.values()), "a Dict space of Box spaces"),
        "action_space": (lambda v: isinstance(v, spaces.Box), "a Box space"),
        "sampling": (lambda v: isinstance(v, type(probe.sampling)), f"a {type(probe.sampling).__name__}"),
        # None: rebuilt from learning_rate at load (a callable learning rate the caller gives again)
        "lr_schedule": (lambda v: v is None or (callable(v) and is_real(v(1.0))), "a learning-rate schedule"),
        "ep_info_buffer": (lambda v: isinstance(v, collections.deque), "a deque"),
        "ep_success_buffer": (lambda v: isinstance(v, collections.deque), "a deque"),
    }
    for key, (ok, what) in expected.items():
        if key not in rebuilt:
            continue
        try:
            good = ok(rebuilt[key])
        except Exception:  # a schedule that cannot be called is simply not a schedule
            good = False
        if not good:
            raise CheckpointError(f"{where}: entry {key!r}: expected {what}, found {rebuilt[key]!r:.100}")


def _check_network_size(where: str, zf: zipfile.ZipFile, probe: Any, rebuilt: dict[str, Any]) -> None:
    """Build the policy on the ``meta`` device and compare its weights' bytes with ``policy.pth``'s: weights the
    file does not hold are an allocation it should not get to ask for."""
    missing = sorted({"observation_space", "action_space"} - set(rebuilt))
    missing += [] if "policy.pth" in zf.namelist() else ["policy.pth"]
    if missing:
        raise CheckpointError(
            f"{where}: expected a model zip with spaces and policy.pth, found no {', '.join(missing)}"
        )
    schedule = rebuilt.get("lr_schedule") or probe.lr_schedule
    try:
        with th.device("meta"):
            policy = probe.policy_class(
                rebuilt["observation_space"], rebuilt["action_space"], schedule, **probe._policy_args()
            )
    except Exception as e:  # the saved policy_kwargs do not describe networks of this policy
        raise CheckpointError(
            f"{where}: its policy_kwargs and spaces do not build {type(probe).__name__}'s networks "
            f"({type(e).__name__}: {_first_line(e)})"
        ) from None
    tensors = list(policy.state_dict().values())
    declared = sum(t.numel() * t.element_size() for t in tensors)
    averaged = "averaged_policy.pth" in zf.namelist()
    if averaged != (probe.ema_decay is not None):
        raise CheckpointError(
            f"{where}: entry 'ema_decay' is {probe.ema_decay!r}, so expected "
            f"{'an' if probe.ema_decay is not None else 'no'} averaged_policy.pth, found "
            f"{'one' if averaged else 'none'}"
        )
    for entry in ("policy.pth", "averaged_policy.pth") if averaged else ("policy.pth",):
        stored = zf.getinfo(entry).file_size
        if declared > stored:
            raise CheckpointError(
                f"{where}: its policy_kwargs declare networks of {sum(t.numel() for t in tensors):,} values "
                f"({declared:,} bytes), more than its {entry} holds ({stored:,} bytes); refusing to allocate them"
            )
