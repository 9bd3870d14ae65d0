"""Marker colours with one meaning in a whole recording: either each grasp's final status (the
same colour at every step, so one sees where grasps that end off target came from), or its
energy e′ on one scale fixed over all steps and all runs."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from explorer.stats import STATUS

# A perceptually ordered ramp (dark violet → teal → yellow), low energy dark.
_RAMP = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]],
                 dtype=np.float64)
_NO_VALUE = (128, 128, 128)
MODES = ("status", "energy")


@dataclass(frozen=True)
class EnergyScale:
    """e′ from ``lo`` (darkest) to ``hi`` (brightest); values outside are clipped."""

    lo: float
    hi: float

    @classmethod
    def over(cls, energies: list[np.ndarray]) -> "EnergyScale":
        """The 5–95 % quantiles of every finite value in ``energies`` (all steps, all runs)."""
        finite = np.concatenate([np.asarray(e, np.float64).ravel() for e in energies])
        finite = finite[np.isfinite(finite)]
        if len(finite) == 0:
            return cls(0.0, 1.0)
        lo, hi = np.quantile(finite, [0.05, 0.95])
        return cls(float(lo), float(max(hi, lo + 1e-9)))

    def colours(self, energy: np.ndarray) -> np.ndarray:
        """``(…, 3)`` uint8 colours; NaN is grey."""
        e = np.asarray(energy, np.float64)
        u = np.clip((e - self.lo) / (self.hi - self.lo), 0.0, 1.0)
        x = np.nan_to_num(u) * (len(_RAMP) - 1)
        i = np.minimum(x.astype(int), len(_RAMP) - 2)
        f = (x - i)[..., None]
        rgb = _RAMP[i] * (1 - f) + _RAMP[i + 1] * f
        rgb[~np.isfinite(e)] = _NO_VALUE
        return rgb.round().astype(np.uint8)

    def legend(self, threshold: float | None) -> str:
        marks = np.linspace(self.lo, self.hi, 5)
        text = " → ".join(f"{_swatch(self.colours(np.array(m)))} {m:.3g}" for m in marks)
        where = "" if threshold is None else (
            f"; the threshold δ = {threshold:.3g} sits at "
            f"{np.clip((threshold - self.lo) / (self.hi - self.lo), 0, 1):.0%} of the scale")
        return (f"Markers: e′ on one scale for every step and run (5–95 % of all values): "
                f"{text}{where}.")


def status_colours(status: np.ndarray) -> np.ndarray:
    """``(…, 3)`` uint8 colours of :data:`~explorer.stats.STATUS` classes."""
    table = np.array([STATUS[i][1] for i in sorted(STATUS)], dtype=np.uint8)
    return table[np.asarray(status, np.int64)]


def status_legend() -> str:
    head = "Markers: each grasp, at every step, in the colour of its status at the final step:"
    return head + "\n\n" + "\n".join(f"- {_swatch(np.array(c))}: {name}"
                                      for name, c in STATUS.values())


_NAMES = {"blue": (31, 119, 230), "orange": (240, 128, 20), "green": (40, 170, 70),
          "red": (200, 50, 60), "purple": (140, 80, 200), "brown": (120, 90, 60),
          "pink": (220, 90, 180), "grey": (128, 128, 128), "yellow": (230, 200, 40),
          "light blue": (90, 150, 230), "magenta": (200, 40, 200), "violet": (68, 1, 84),
          "teal": (33, 145, 140), "dark blue": (59, 82, 139), "light green": (94, 201, 98)}


def colour_name(rgb) -> str:
    """The nearest of a few plain colour names (text documents in the viewer show no
    colour, so legends name them)."""
    c = np.asarray(rgb, np.float64)[:3]
    return min(_NAMES, key=lambda n: float(np.sum((np.array(_NAMES[n]) - c) ** 2)))


def _swatch(rgb) -> str:
    return f"**{colour_name(rgb)}**"
