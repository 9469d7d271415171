"""Mixed-precision training: bfloat16 matmuls with float32 master weights and float32 density algebra.

``precision="bf16"`` runs each gradient step's forward pass under ``torch.autocast(device, torch.bfloat16)``:
linear layers (``addmm``, ``mm``, ``linear``) take bfloat16 copies of their float32 inputs and weights, so the
matmuls run on the CPU's AVX512-BF16 / AMX instructions (oneDNN) or CUDA's tensor cores. Every network's output
layer computes in float32 (:class:`sb3_nfhiql.common.nn.networks.OutputLinear`, in a :func:`float32_region` on
:func:`upcast` inputs), so values, log-determinants, log-probabilities, expectile and AWR weights keep float32
resolution. Parameters, gradients and Adam's
state stay float32: the optimiser updates the master weights.

Unlike ``matmul_precision="medium"`` (a float32 matmul that may round its inputs inside), autocast hands oneDNN
true bfloat16 operands, which is what its fast kernels need: docs/DESIGN.md, "Precision".
"""

from __future__ import annotations

from contextlib import AbstractContextManager, nullcontext
from typing import Any

import torch as th

#: the values of ``precision``
PRECISIONS = ("fp32", "bf16")


def _cpu_flags() -> dict[str, Any]:
    try:
        return dict(th._C._cpu._get_cpu_capability())
    except (AttributeError, RuntimeError):  # another torch build: no way to tell, so no claim of support
        return {}


def bf16_unsupported(device: th.device) -> str | None:
    """Why ``device`` cannot train in bfloat16 at speed, or None where it can.

    A CPU needs AVX512-BF16 or AMX-BF16: without them oneDNN emulates bfloat16 and a step gets slower, not faster.

    :param device: the model's device
    """
    if device.type == "cuda":
        if th.cuda.is_bf16_supported():
            return None
        return f"the CUDA device {th.cuda.get_device_name(device)!r} has no bfloat16 support"
    if device.type == "cpu":
        flags = _cpu_flags()
        if flags.get("avx512_bf16") or flags.get("amx_bf16"):
            return None
        name = flags.get("cpu_name") or "this CPU"
        return f"{name} has neither AVX512-BF16 nor AMX-BF16 (bfloat16 would be emulated, slower than float32)"
    return f"bfloat16 training is implemented for 'cpu' and 'cuda' devices, found {device.type!r}"


def check_precision(precision: Any, device: th.device | None = None) -> None:
    """Refuse an unknown ``precision``, and ``"bf16"`` on a device without bfloat16 hardware.

    :param precision: the value given
    :param device: the model's device (None: check the value only)
    """
    if precision not in PRECISIONS:
        raise ValueError(f"precision: expected one of {PRECISIONS}, found {precision!r}")
    if precision == "bf16" and device is not None:
        reason = bf16_unsupported(device)
        if reason is not None:
            raise ValueError(f"precision: expected a device with bfloat16 hardware for 'bf16', found that {reason}; "
                             "use precision='fp32'")


def training_autocast(precision: str, device: th.device) -> AbstractContextManager[Any]:
    """The context a gradient step's forward pass runs in: autocast to bfloat16 for ``"bf16"``, nothing for
    ``"fp32"``.

    :param precision: ``"fp32"`` or ``"bf16"``
    :param device: the model's device
    """
    if precision == "bf16":
        return th.autocast(device.type, dtype=th.bfloat16)
    return nullcontext()


def float32_region(x: th.Tensor) -> AbstractContextManager[Any]:
    """Autocast off for a block on ``x``'s device: small products (a flow's ``[dim, dim]`` mixing) stay float32.

    :param x: a tensor on the device the block runs on
    """
    return th.autocast(x.device.type, enabled=False)


def upcast(x: th.Tensor) -> th.Tensor:
    """A network's bfloat16 / float16 output as float32, anything else as it is (float32 and float64 untouched:
    no op, no copy, no autograd node), so that densities and losses are summed in at least float32.

    :param x: a network's output
    """
    return x.float() if x.dtype in (th.bfloat16, th.float16) else x
