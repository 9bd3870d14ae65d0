"""Option groups the subcommands share (the sampler's schedule, the lift simulation, seed and
progress). Defaults come from the config dataclasses and help shows each once."""

from __future__ import annotations

import argparse
import math
import os

from cgdf.commandline import HelpFormatter, add_command, defaults, subcommands  # noqa: F401
from cgdf.diffusion.schedule import LangevinSchedule
from cgdf.sampling.reseed import SCORES, Reseeding
from cgdf.sim.scene import LiftConfig


def schedule_arguments(p: argparse.ArgumentParser) -> None:
    """The Langevin schedule's options, for every command that samples."""
    d = LangevinSchedule()
    g = p.add_argument_group("sampler schedule")
    g.add_argument("--steps", type=int, default=d.steps, help="annealed Langevin steps")
    g.add_argument("--fit-steps", type=int, default=d.fit_steps, help="noiseless final steps")
    g.add_argument("--fit-step", type=float, default=d.fit_step,
                   help="step size of the fit steps (~3e-4 for σ-scaled models)")
    g.add_argument("--noise-scale", type=float, nargs="+", default=[d.noise_start, d.noise_end],
                   metavar="SCALE",
                   help="noise of the annealed steps: one value for a constant (SE3DiF: 0.5), "
                        "or START END for a linear ramp")


def start_argument(p: argparse.ArgumentParser) -> None:
    """Where constrained sampling starts its grasps."""
    p.add_argument("--start", default="region", choices=("region", "object"),
                   help="draw starting grasp centers in each target region's box grown by 5 cm, "
                        "or in the whole object's (the paper's sampler)")


def schedule_from(args: argparse.Namespace) -> LangevinSchedule:
    """The schedule of :func:`schedule_arguments`' options, checked."""
    if args.steps < 1 or args.fit_steps < 0 or not args.fit_step > 0:
        raise ValueError("--steps must be >= 1, --fit-steps >= 0 and --fit-step > 0")
    noise = args.noise_scale
    if len(noise) not in (1, 2) or not all(0 <= x < math.inf for x in noise):
        raise ValueError(f"--noise-scale takes one or two finite values >= 0 (a constant, or "
                         f"START END), got {' '.join(map(str, noise))}")
    return LangevinSchedule(steps=args.steps, fit_steps=args.fit_steps, fit_step=args.fit_step,
                            noise_start=noise[0], noise_end=noise[-1])


def reseed_arguments(p: argparse.ArgumentParser, recall: str = "auto",
                     reseed: str = "auto") -> None:
    """Re-seeding the worst grasps from the best between steps (by default ``reseed``), and
    recalling strays (by default ``recall``), for every command that samples."""
    d = Reseeding()
    g = p.add_argument_group("re-seeding")
    g.add_argument("--reseed", default=reseed, metavar="STEPS",
                   help="after these outer steps (comma-separated, 0-based), replace each "
                        "region's worst grasps by jittered copies of its best; auto: 20 and 10 "
                        "steps before the annealed stage's last, after it and 20 fit steps "
                        "later (49,59,69,89 by default); none: never, the paper's sampler "
                        "(default %(default)s)")
    g.add_argument("--reseed-keep", type=float, default=None, metavar="SHARE",
                   help=f"the share of each region's grasps a re-seeding keeps (default {d.keep})")
    g.add_argument("--reseed-by", default=None, choices=SCORES,
                   help="rank grasps by the grasp evaluator (from the cloud alone) or by the "
                        f"energy (default {d.by})")
    g.add_argument("--recall-strays", default=recall, metavar="STEPS",
                   help="after these outer steps, replace each grasp whose center lies farther "
                        "than 2 cm plus the cloud's point spacing from every cloud point by a "
                        "jittered copy of another grasp of its region; auto: 20 and 10 steps "
                        "before the annealed stage's last, after it and every 20 fit steps after "
                        "that (49,59,69,89,109 by default); none: never (default %(default)s)")


def _steps(text: str, flag: str, *, auto: bool = False) -> tuple[int, ...] | None:
    """Comma-separated outer steps, ``none`` (``()``) or, with ``auto``, ``auto`` (``None``:
    the schedule's default)."""
    word = text.strip().lower()
    if word == "none":
        return ()
    if auto and word == "auto":
        return None
    try:
        return tuple(int(t) for t in text.split(","))
    except ValueError:
        words = "none or auto" if auto else "none"
        raise ValueError(f"{flag} takes comma-separated step numbers or {words}, got "
                         f"{text!r}") from None


def reseed_from(args: argparse.Namespace) -> Reseeding:
    """The re-seeding of :func:`reseed_arguments`' options, checked."""
    steps = _steps(args.reseed, "--reseed", auto=True)
    shape = {k: v for k, v in (("keep", args.reseed_keep), ("by", args.reseed_by))
             if v is not None}
    if shape and steps == ():
        raise ValueError("--reseed-keep and --reseed-by shape the re-seeding of --reseed STEPS; "
                         "without it there is none")
    return Reseeding(at=steps, strays=_steps(args.recall_strays, "--recall-strays", auto=True),
                     **shape)


def lift_arguments(p: argparse.ArgumentParser) -> None:
    """The GSR lift simulation's options."""
    d = LiftConfig()
    g = p.add_argument_group("GSR simulation (MuJoCo)")
    g.add_argument("--sim-gripper", default=d.gripper, help="simulated gripper (franka_long, da2)")
    g.add_argument("--sim-friction", type=float, default=d.friction,
                   help="friction of object and fingers")
    g.add_argument("--sim-density", type=float, default=d.density, help="object density (kg/m³)")
    g.add_argument("--sim-force", type=float, default=d.finger_force,
                   help="closing force per finger (N)")
    g.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                   help="parallel simulation processes")


def lift_from(args: argparse.Namespace) -> LiftConfig:
    return LiftConfig(gripper=args.sim_gripper, friction=args.sim_friction,
                      density=args.sim_density, finger_force=args.sim_force)


def seed_argument(p: argparse.ArgumentParser, default: int = 0) -> None:
    p.add_argument("--seed", type=int, default=default, help="random seed")


def progress_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--no-progress", action="store_true",
                   help="no progress bar (there is none when stderr is not a terminal)")
