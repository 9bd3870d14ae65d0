"""Checks for the numeric fields of the frozen settings dataclasses (model, training, lift,
evaluator, labels, distillation)."""

from __future__ import annotations

import math
from dataclasses import fields


def check_numbers(settings, prefix: str, *, skip: tuple[str, ...] = (),
                  may_be_zero: tuple[str, ...] = (), positive: str = "positive") -> None:
    """Raises ``ValueError("{prefix}{name} must be {positive} …")`` unless every field of the
    dataclass ``settings`` outside ``skip`` is a finite number above zero (at or above zero for
    ``may_be_zero``). NaN and non-numbers fail."""
    for f in fields(settings):
        if f.name in skip:
            continue
        value = getattr(settings, f.name)
        zero_ok = f.name in may_be_zero
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        if not (number and math.isfinite(value) and (value >= 0 if zero_ok else value > 0)):
            raise ValueError(f"{prefix}{f.name} must be {'>= 0' if zero_ok else positive}, "
                             f"got {value}")


def check_choices(settings, prefix: str, choices: dict[str, tuple[str, ...]]) -> None:
    """Raises ``ValueError("{prefix}{name}: expected one of …")`` for the first field of
    ``settings`` named in ``choices`` whose value is not among its allowed ones."""
    for name, allowed in choices.items():
        value = getattr(settings, name)
        if value not in allowed:
            raise ValueError(f"{prefix}{name}: expected one of {allowed}, got {value!r}")


def check_counts(settings, prefix: str, names: tuple[str, ...]) -> None:
    """Raises ``ValueError("{prefix}{name} must be >= 1, got …")`` for the first of ``names``
    whose value in ``settings`` is below 1."""
    for name in names:
        if getattr(settings, name) < 1:
            raise ValueError(f"{prefix}{name} must be >= 1, got {getattr(settings, name)}")
