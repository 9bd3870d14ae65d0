"""Which arithmetic the energy runs in while sampling: float32, or bfloat16 autocast where the
hardware has units for it.

bfloat16 matmuls are fast only on hardware that computes them natively: Intel AMX tiles or
AVX-512 BF16 on a CPU, or a CUDA GPU with bf16 support. Elsewhere (an AVX2-only CPU) PyTorch
converts every operand and the matmul runs far slower than in float32. ``auto`` therefore picks
bf16 only where :func:`detect` finds such units, float32 otherwise; ``fp32`` and ``bf16`` force
one. Forcing ``bf16`` on hardware without the units is allowed (to test that path anywhere),
and :func:`warning` says it will be slow.

Importable without torch (the command line's choices); torch is loaded by the functions that
need it.

:func:`choose` is the decision alone, on capability flags, so it can be checked for any machine;
:func:`resolve` applies it to this one.
"""

from __future__ import annotations

import contextlib
import functools
from dataclasses import dataclass

PRECISIONS = ("auto", "fp32", "bf16")


@dataclass(frozen=True)
class Capabilities:
    """What the device running the energy can do in bfloat16."""

    device: str
    """``cpu`` or ``cuda``."""
    amx: bool = False
    """Intel AMX tiles (CPU)."""
    avx512_bf16: bool = False
    """AVX-512 BF16 instructions (CPU)."""
    cuda_bf16: bool = False
    """A CUDA device with native bf16 support."""

    @property
    def native_bf16(self) -> bool:
        """Whether bf16 matmuls run in hardware here."""
        if self.device == "cuda":
            return self.cuda_bf16
        return self.amx or self.avx512_bf16


def check(precision: str) -> str:
    """``precision`` if it is one of :data:`PRECISIONS`; a ValueError otherwise."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision: expected one of {PRECISIONS}, got {precision!r}")
    return precision


def choose(requested: str, caps: Capabilities) -> str:
    """The precision (``fp32`` or ``bf16``) a run asking for ``requested`` gets on a device with
    ``caps``: ``auto`` is bf16 where the device has native bf16 units, fp32 elsewhere."""
    check(requested)
    if requested != "auto":
        return requested
    return "bf16" if caps.native_bf16 else "fp32"


@functools.lru_cache(maxsize=None)
def detect(device: str = "cpu") -> Capabilities:
    """This machine's bf16 capabilities for ``device`` (``cpu`` or ``cuda``)."""
    import torch

    if device == "cuda":
        ok = torch.cuda.is_available() and torch.cuda.is_bf16_supported()
        return Capabilities("cuda", cuda_bf16=bool(ok))
    if device != "cpu":
        raise ValueError(f"precision: unknown device type {device!r} (cpu or cuda)")
    def probe(name: str) -> bool:  # private torch API: absent means "not supported"
        return bool(getattr(torch.cpu, name, lambda: False)())

    return Capabilities("cpu", amx=probe("_is_amx_tile_supported"),
                        avx512_bf16=probe("_is_avx512_bf16_supported"))


def resolve(requested: str, device: str = "cpu") -> str:
    """:func:`choose` on this machine."""
    return choose(requested, detect(device))


def warning(requested: str, device: str = "cpu") -> str | None:
    """A note for the user when ``requested`` forces bf16 on a device without native units
    (``None`` otherwise)."""
    caps = detect(device)
    if check(requested) == "bf16" and not caps.native_bf16:
        units = "a CUDA GPU with bf16" if device == "cuda" else "AMX or AVX-512 BF16"
        return (f"--precision bf16 on a {device} without {units}: bf16 is emulated there and "
                f"sampling runs several times slower than in fp32 (--precision auto picks fp32 "
                f"here)")
    return None


def autocast(precision: str, device: str = "cpu"):
    """A context in which the energy runs at ``precision`` (``fp32``: no autocast)."""
    if precision == "bf16":
        import torch


        return torch.autocast(device_type=device, dtype=torch.bfloat16)
    if precision != "fp32":
        raise ValueError(f"precision: expected fp32 or bf16 once resolved, got {precision!r}")
    return contextlib.nullcontext()
