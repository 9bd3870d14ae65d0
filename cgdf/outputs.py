"""Files a command writes: checked against its inputs and each other before anything is
written, refused when they exist unless the user asked to overwrite, and written under a
temporary name beside the real one (``NAME.partial``, locked while written, so a second run on
the same output is refused) and renamed to the real name only when complete. An interrupted run
leaves its ``.partial`` (a run log up to its last step) and never a half-file under the name."""

from __future__ import annotations

import fcntl
import json
import os
from pathlib import Path

PARTIAL = ".partial"


class OutputError(ValueError):
    """An output that would overwrite an input, another output or an existing file, or that
    another run is writing."""


def partial_path(path: str | os.PathLike) -> Path:
    """Where ``path`` is written until it is complete."""
    path = Path(path)
    return path.with_name(path.name + PARTIAL)


def check_outputs(outputs: dict[str, str | os.PathLike | None],
                  inputs: dict[str, str | os.PathLike | None], *, overwrite: bool) -> None:
    """Refuses (``OutputError``) an output that is one of the inputs or another output, whose
    directory cannot hold it, or that exists while ``overwrite`` is false. ``None`` entries
    (outputs not asked for) are skipped; names are the user's (``--out``)."""
    outs = {name: Path(p) for name, p in outputs.items() if p is not None}
    ins = {name: Path(p) for name, p in inputs.items() if p is not None}
    for i, (name, path) in enumerate(outs.items()):
        for other, other_path in list(outs.items())[:i]:
            if _same_file(path, other_path):
                raise OutputError(f"{name} {path} is also {other}: give them different paths")
        for in_name, in_path in ins.items():
            if _same_file(path, in_path):
                raise OutputError(f"{name} {path} is an input ({in_name}): writing it would "
                                  f"destroy it; choose another path")
        if path.is_dir():
            raise OutputError(f"{name} {path} is a directory; give a file path")
        parent = path.parent
        if parent.exists() and not parent.is_dir():
            raise OutputError(f"{name} {path}: {parent} is a file, not a directory")
        if path.exists() and not overwrite:
            raise OutputError(f"{name} {path} exists; pass --overwrite to replace it, or choose "
                              f"another path")


def require_suffix(name: str, path: str | os.PathLike | None, suffix: str) -> None:
    """Refuses an output path without ``suffix`` (a recording named ``run.mcap``)."""
    if path is not None and Path(path).suffix.lower() != suffix:
        raise OutputError(f"{name}: expected a {suffix} path, got {path}")


class StagedFile:
    """``path`` being written: the bytes go to ``path.partial``, held under an exclusive lock;
    :meth:`commit` renames it to ``path``, :meth:`abandon` leaves it where it is.

    A ``.partial`` that another process holds locked is another run writing the same output
    (refused); an unlocked one is what a killed run left, replaced only with ``overwrite``.
    """

    def __init__(self, path: str | os.PathLike, *, overwrite: bool = False) -> None:
        self.path = Path(path)
        self.partial = partial_path(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.partial, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise OutputError(f"{self.path}: another run is writing it now ({self.partial} is "
                              f"locked); wait for it or choose another path") from None
        if os.fstat(fd).st_size > 0 and not overwrite:
            os.close(fd)
            raise OutputError(f"{self.partial} is left from a run that stopped (read it, e.g. "
                              f"with cgdf-explore, or remove it); pass --overwrite to replace it")
        os.ftruncate(fd, 0)
        self.file = os.fdopen(fd, "w+b")
        self.done = False

    def commit(self) -> Path:
        """The complete file under its real name (the lock goes with the handle)."""
        self.file.flush()
        os.fsync(self.file.fileno())
        os.replace(self.partial, self.path)
        self.file.close()
        self.done = True
        return self.path

    def abandon(self) -> Path:
        """Stops writing; the incomplete file stays at :attr:`partial`."""
        if not self.file.closed:
            self.file.close()
        return self.partial


def _same_file(a: Path, b: Path) -> bool:
    """The same file: one resolved path (``d/x/../b.h5`` is ``d/b.h5``), or, for files that
    exist, one inode (links)."""
    if a.resolve() == b.resolve():
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def write_json(path: str | os.PathLike, doc) -> None:
    """Writes ``doc`` as indented JSON, atomically (:func:`write_text`)."""
    write_text(path, json.dumps(doc, indent=1))


def write_text(path: str | os.PathLike, text: str) -> None:
    """Writes ``text`` under a temporary name unique to this process, then renames it into
    place: a reader (or a second writer) never sees half a file."""
    path = Path(path)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.part")
    tmp.write_text(text)
    os.replace(tmp, path)
