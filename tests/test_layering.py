"""The package's layering: imports only point down the data flow, and the run-log readers and
the explorer never load torch or the model."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Each top-level part of ``cgdf`` and the lowest layer it sits on; a module may import its own
# part and parts of lower rank only. Rank 0 holds leaves that import nothing of ours above kin.
RANKS = {
    "_kin": 0, "kin": 0, "config_checks": 0, "progress": 0, "commandline": 0, "checkpoints": 0,
    "outputs": 0, "precision": 0,
    "runlog": 1,
    "grasp": 2,
    "objects": 3,
    "data": 4,
    "model": 5,
    "evaluator": 6,
    "diffusion": 7,
    "sampling": 8,
    "sim": 9,
    "eval": 10,
    "train": 11,
    "geometry_demo": 12,
    "cli": 13,
}
EXPLORER_MAY_IMPORT = {"kin", "_kin", "grasp", "runlog", "commandline", "progress", "config_checks",
                       "outputs"}


def _our_imports(path: Path) -> list[tuple[int, str]]:
    """``(line, module)`` of every ``cgdf`` / ``explorer`` import in a file, lazy ones included."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "cgdf":  # ``from cgdf import kin`` (or ``__version__``)
                found += [(node.lineno, "cgdf" if a.name.startswith("__") else f"cgdf.{a.name}")
                          for a in node.names]
            else:
                found.append((node.lineno, node.module))
    return [(line, m) for line, m in found if m.split(".")[0] in ("cgdf", "explorer")]


def _part(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if parts[0] == "cgdf" and len(parts) > 1 else None


def test_every_part_of_the_package_has_a_rank():
    parts = {p.stem if p.is_file() else p.name for p in (ROOT / "cgdf").iterdir()
             if (p.suffix in (".py", ".so") or (p / "__init__.py").is_file())
             and p.name != "__init__.py" and not p.name.startswith("__")}
    parts = {p.split(".")[0] for p in parts}
    assert parts <= set(RANKS), f"parts without a rank: {sorted(parts - set(RANKS))}"


def test_imports_only_point_down():
    wrong = []
    for path in sorted((ROOT / "cgdf").rglob("*.py")):
        here = _part("cgdf." + ".".join(path.relative_to(ROOT / "cgdf").with_suffix("").parts))
        for line, module in _our_imports(path):
            there = _part(module)
            if here is None or there is None or there == here:
                continue
            if RANKS[there] > RANKS[here] or (RANKS[there] == RANKS[here] and RANKS[here] > 0):
                wrong.append(f"{path.relative_to(ROOT)}:{line}: {here} imports {module}")
    assert not wrong, "imports that point up (or sideways):\n" + "\n".join(wrong)


def test_the_explorer_imports_only_the_log_and_geometry_layers():
    wrong = []
    for path in sorted((ROOT / "explorer").rglob("*.py")):
        for line, module in _our_imports(path):
            there = _part(module)
            if module.startswith("cgdf.") and there not in EXPLORER_MAY_IMPORT:
                wrong.append(f"{path.relative_to(ROOT)}:{line}: {module}")
    assert not wrong, "\n".join(wrong)


def test_the_layering_test_sees_a_back_edge(tmp_path):
    # The checker itself: a model module importing the sampler is reported.
    bad = tmp_path / "energy.py"
    bad.write_text("from cgdf.sampling.sampler import sample\n")
    (line, module), = _our_imports(bad)
    assert RANKS[_part(module)] > RANKS["model"] and line == 1


def test_the_command_line_starts_without_torch():
    script = ("import sys; from cgdf.cli import make_parser; make_parser(); "
              "assert 'torch' not in sys.modules")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         cwd=ROOT)
    assert out.returncode == 0, out.stderr
