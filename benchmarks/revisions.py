"""The code before and after, side by side: a source tree of another revision, and commands run
in a new process against either tree (for the BEFORE/AFTER columns of ``bench_demo.py`` and
``bench_startup.py``).

A revision is exported with ``git archive`` (no worktree is registered, nothing in the
repository changes) into ``$TMPDIR/quadlog-bench-rev-<rev>``, once. A command runs with that
tree first on ``sys.path`` (``PYTHONPATH`` and the working directory both: ``python -m`` puts
the working directory first), so ``import quadlog`` is that revision's code with this
environment's dependencies.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import tarfile
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BEFORE_REV = "68375e4"
"""The main branch before issue 26 (cold start, lazy imports, kernel specialisation)."""


def export_revision(rev: str) -> Path:
    """A source tree of ``rev`` (its ``quadlog``, ``pipelines``, ``datasets``, ``reports``)."""
    full = subprocess.run(
        ["git", "-C", str(REPO), "rev-parse", "--verify", f"{rev}^{{commit}}"],
        capture_output=True,
        text=True,
        check=False,
    )
    if full.returncode != 0:
        raise SystemExit(f"--before {rev}: not a revision of {REPO} ({full.stderr.strip()})")
    sha = full.stdout.strip()
    dest = Path(tempfile.gettempdir()) / f"quadlog-bench-rev-{sha[:12]}"
    if (dest / "quadlog" / "__init__.py").is_file():
        return dest
    part = dest.with_name(dest.name + f".part{os.getpid()}")
    part.mkdir(parents=True, exist_ok=True)
    archive = subprocess.run(
        ["git", "-C", str(REPO), "archive", "--format=tar", sha],
        capture_output=True,
        check=True,
    )
    tar_path = part / "src.tar"
    tar_path.write_bytes(archive.stdout)
    with tarfile.open(tar_path) as tar:
        tar.extractall(part, filter="data")
    tar_path.unlink()
    part.rename(dest)
    return dest


@dataclass(frozen=True)
class Tree:
    """A source tree to run quadlog from, with its own compile cache folder."""

    label: str
    root: Path
    numba_cache: Path

    def env(self, **extra: str) -> dict[str, str]:
        env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
        env |= {"PYTHONPATH": str(self.root), "NUMBA_CACHE_DIR": str(self.numba_cache)}
        return env | extra


def trees(before: str, scratch: Path) -> tuple[Tree, Tree]:
    """(BEFORE, AFTER): ``before`` is a directory holding a ``quadlog`` package or a revision;
    AFTER is this checkout."""
    b = Path(before)
    root = b if (b / "quadlog" / "__init__.py").is_file() else export_revision(before)
    return (
        Tree(f"before ({before})", root.resolve(), scratch / "numba-before"),
        Tree("after (this tree)", REPO, scratch / "numba-after"),
    )


@dataclass(frozen=True)
class Run:
    wall: float
    cpu: float
    returncode: int
    stdout: str
    stderr: str


def run(
    tree: Tree, args: list[str], env: dict[str, str] | None = None, timeout: float = 900
) -> Run:
    """``python ARGS`` in a new process against ``tree``: wall and CPU seconds, output."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run(
        [sys.executable, *args],
        cwd=tree.root,
        env=env if env is not None else tree.env(),
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return Run(wall, cpu, res.returncode, res.stdout, res.stderr)


def load() -> str:
    """The 1, 5 and 15 minute load averages, as printed."""
    a, b, c = os.getloadavg()
    return f"load average {a:.1f} / {b:.1f} / {c:.1f} (1/5/15 min), {os.cpu_count()} cores"
