"""The step loop every trainer shares: train steps with their logs, validation and checkpoints
when due, a wall-time limit, and a checkpoint at the end.

A trainer subclasses :class:`StepLoop` and provides ``config`` (with ``steps``, ``val_every``,
``checkpoint_every`` and ``max_minutes``), ``step``, ``history`` and the methods below that raise
``NotImplementedError``.
"""

from __future__ import annotations

import time

from cgdf.progress import ProgressBar


class StepLoop:
    progress_label = "training"
    status_keys: tuple[str, ...] = ()
    """Losses the progress bar shows."""

    def train_step(self) -> dict[str, float]:
        """One optimiser step (``step`` advanced); its losses."""
        raise NotImplementedError

    def validate(self) -> dict[str, float]:
        """Validation losses, ``{}`` without validation data."""
        raise NotImplementedError

    def save(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        """Finishes the logs."""
        raise NotImplementedError

    def _log(self, topic: str, record: dict) -> None:
        raise NotImplementedError

    def _finish(self) -> None:
        """Runs once training has reached its steps or its time, before the last checkpoint."""

    def _agree(self, flag: bool) -> bool:
        """Whether to act on ``flag``; processes that train together must all agree."""
        return flag

    def _shows_progress(self) -> bool:
        return True

    def run(self, progress: bool = True, until: int | None = None) -> dict:
        """Trains to ``config.steps`` (or stops after step ``until``, as an interruption would),
        checkpointing on the way and at the end."""
        start = time.perf_counter()
        limit = self.config.max_minutes * 60
        stop = self.config.steps if until is None else min(until, self.config.steps)
        bar = ProgressBar(self.progress_label, self.config.steps, completed=self.step,
                          enabled=progress and self._shows_progress())
        last: dict[str, float] = {}
        stopped_by_time = False
        try:
            with bar:
                while self.step < stop:
                    last = self._one_step()
                    bar.update(completed=self.step, status=" ".join(
                        f"{k} {v:.4f}" for k, v in last.items() if k in self.status_keys))
                    # Under data parallelism each process reads its own clock; they must agree
                    # to stop, or one would go on alone into the next step's all-reduce.
                    if limit and self._agree(time.perf_counter() - start > limit):
                        stopped_by_time = True
                        break
        except BaseException:
            self.close()  # the log keeps every finished step; the last checkpoint stands
            raise
        finished = self.step >= self.config.steps or stopped_by_time
        if finished:
            self._finish()
        self.save()
        if finished:
            self.close()
        return {"step": self.step, "minutes": (time.perf_counter() - start) / 60, **last}

    def _one_step(self) -> dict[str, float]:
        """A training step, with its logs, validation and checkpoint when due."""
        last = self.train_step()
        self._log("/train", last)
        if self.step % self.config.val_every == 0 or self.step == self.config.steps:
            last.update(self._record_validation())
        if self.step % self.config.checkpoint_every == 0:
            self.save()
        return last

    def _record_validation(self) -> dict[str, float]:
        """Validates now, logging the result and adding it to ``history``."""
        val = self.validate()
        if val:
            self._log("/val", val)
            self.history.append({"step": self.step, **val})
        return val
