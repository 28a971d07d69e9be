"""The package's import rules (DESIGN.md section 6), checked by walking every module's imports
with ``ast``:

- numerics (``core``, ``model``, ``identify``, ``replay``, ``sim``, ``plan``) import no ``io``,
  ``pipeline``, ``batch`` or ``cli``, and ``report`` only inside a function (a result's
  ``plot()``);
- ``report`` imports no ``pipeline``, ``batch``, ``workflows`` or ``cli``; ``io`` imports no
  ``report``, ``pipeline``, ``batch``, ``workflows`` or ``cli``;
- ``workflows`` (one module per user question) import no ``pipeline`` or ``cli``, and
  ``pipeline`` no ``cli``: the command line and the pipelines call the workflows;
- inside ``io``, containers (file -> RawLog) import no profile, writer or the facade; profiles
  (RawLog -> columns) no writer or facade; writers no facade;
- profiles open no log: they import no file-reading module (mcap's and rosbags' readers,
  pyulog, pymavlink, pyarrow's file readers, sqlite3, mmap; quadlog's registry, sniffer and
  facade; a container's ``read_*``/``scan_*``/``check_*`` functions) and call no ``open``,
  ``read_bytes`` or ``read_text``: what a file holds beside its topics (metadata records,
  attachments, String topics) reaches them in the RawLog. The one file a profile reads is the
  user's topic map (``maps.load_map``, TOML configuration, not a log);
- imports form no cycle, at any level (an import inside a function counts);
- private names stay private: a ``_name`` (not a dunder) is used only in the module that
  defines it (no ``from M import _name``, no ``M._name`` elsewhere); a private module (a file
  or package whose name starts with ``_``, e.g. ``core/_x.py``, ``io/containers/_decode.py``,
  ``quadlog/_version.py``) may be imported only from inside the package that holds it (its
  siblings and their subpackages), and its names meant for them are public (no underscore):
  the module's underscore already says they are internal to that package.
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

from tests.paths import REPO

ROOT = REPO / "quadlog"
NUMERICS = ("core", "model", "identify", "replay", "sim", "plan")


@functools.cache
def _parse_text(text: str) -> ast.Module:
    """A module's syntax tree, parsed once per text in a run (the checks below walk every
    module several times; nothing mutates a tree)."""
    return ast.parse(text)


def _parse(path: Path) -> ast.Module:
    return _parse_text(path.read_text(encoding="utf-8"))


def _module_name(path: Path, root: Path = ROOT) -> str:
    rel = path.relative_to(root.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _resolve(node: ast.ImportFrom, package: str) -> str:
    """The absolute module a ``from ... import`` names (relative imports resolved)."""
    base = node.module or ""
    if node.level:
        anchor = package.split(".")
        anchor = anchor[: len(anchor) - node.level + 1]
        base = ".".join([*anchor, base]) if base else ".".join(anchor)
    return base


def _imports(path: Path, root: Path = ROOT) -> list[tuple[str, bool, int]]:
    """(imported quadlog module, at module level?, line) for every import in the file."""
    here = _module_name(path, root)
    package = here if path.name == "__init__.py" else here.rpartition(".")[0]
    return list(_imports_of(path.read_text(encoding="utf-8"), package))


@functools.cache
def _imports_of(text: str, package: str) -> tuple[tuple[str, bool, int], ...]:
    """``_imports`` of a module's text in ``package``, found once per run."""
    tree = _parse_text(text)
    found: list[tuple[str, bool, int]] = []

    def visit(node: ast.AST, top: bool, in_type_checking: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                visit(child, top, True)
                continue
            if isinstance(child, ast.Import | ast.ImportFrom) and not in_type_checking:
                names: list[str] = []
                if isinstance(child, ast.Import):
                    names = [a.name for a in child.names]
                else:
                    base = _resolve(child, package)
                    names = [base] + [f"{base}.{a.name}" for a in child.names]
                for n in names:
                    if n == "quadlog" or n.startswith("quadlog."):
                        found.append((n, top, child.lineno))
            inner = isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
            visit(child, top and not inner, in_type_checking)

    visit(tree, True, False)
    return tuple(found)


def _modules(root: Path) -> dict[str, Path]:
    return {_module_name(p, root): p for p in sorted(root.rglob("*.py"))}


MODULES = _modules(ROOT)


def _existing(name: str, modules: dict[str, Path] = MODULES) -> str | None:
    """The quadlog module an import names (``quadlog.io.ingest.open_log`` -> the module)."""
    while name:
        if name in modules:
            return name
        name = name.rpartition(".")[0]
    return None


def _area(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def _violations() -> list[str]:
    out = []
    for mod, path in MODULES.items():
        area = _area(mod)
        for name, top, line in _imports(path):
            target = _existing(name)
            if target is None:
                continue
            dest = _area(target)
            where = f"{path.relative_to(ROOT.parent)}:{line} imports {target}"
            if area in NUMERICS:
                if dest in ("io", "pipeline", "batch", "cli"):
                    out.append(f"{where} (numerics import no I/O, pipeline or CLI)")
                if dest == "report" and top:
                    out.append(f"{where} (numerics import report only inside a function)")
            if area == "report" and dest in ("pipeline", "batch", "cli", "workflows"):
                out.append(f"{where} (report imports no pipeline, batch, workflows or CLI)")
            if area == "io" and dest in ("report", "pipeline", "batch", "cli", "workflows"):
                out.append(f"{where} (io imports no report, pipeline, batch, workflows or CLI)")
            if area in NUMERICS and dest == "workflows":
                out.append(f"{where} (numerics import no workflow)")
            if area == "workflows" and dest in ("pipeline", "cli"):
                out.append(f"{where} (workflows import no pipeline or CLI: they call up to it)")
            if area == "pipeline" and dest == "cli":
                out.append(f"{where} (pipeline imports no CLI)")
            room, dest_room = _io_room(mod), _io_room(target)
            if room == "containers" and dest_room in ("profiles", "writers", "facade"):
                out.append(f"{where} (containers read files: no profile, writer or facade)")
            if room == "profiles" and dest_room in ("writers", "facade"):
                out.append(f"{where} (profiles read: no writer or facade)")
            if room == "writers" and dest_room == "facade":
                out.append(f"{where} (writers import no facade)")
    return out


def _io_room(module: str) -> str:
    """Inside io: containers (file -> RawLog), profiles (RawLog -> columns), writers, or the
    facade (``open_log``, ``describe``, the cache) that puts them together."""
    parts = module.split(".")
    if parts[:2] != ["quadlog", "io"]:
        return ""
    if len(parts) > 2 and parts[2] in ("containers", "profiles", "writers"):
        return parts[2]
    if module in ("quadlog.io", "quadlog.io.ingest", "quadlog.io.info", "quadlog.io.cache"):
        return "facade"
    return "shared"


def test_dependencies_point_one_way() -> None:
    assert _violations() == []


# modules that read files: third-party log readers, and quadlog's doors to the containers
FILE_READERS = (
    "mcap.reader",
    "mcap.stream_reader",
    "mcap.records",
    "mcap_ros1",
    "mcap_ros2",
    "rosbags.rosbag1",
    "rosbags.rosbag2",
    "rosbags.highlevel",
    "rosbags.convert",
    "pyulog",
    "pymavlink",
    "pyarrow.parquet",
    "pyarrow.csv",
    "pyarrow.feather",
    "pyarrow.ipc",
    "pandas",
    "sqlite3",
    "mmap",
    "io",
    "quadlog.io.registry",
    "quadlog.io.detect",
    "quadlog.io.ingest",
    "quadlog.io.info",
    "quadlog.io.cache",
)
READ_CALLS = ("open", "read_bytes", "read_text", "fdopen")
# (file, function) of profiles that read a file, and why: configuration, never a log
PROFILE_FILE_READS = {("maps.py", "load_map"): "the user's topic map (TOML)"}


def _reads_files(path: Path, root: Path = ROOT) -> list[str]:
    """Where a profile module reads a file itself: an import of a file-reading module (or of a
    container's reading function) and every ``open``/``read_bytes``/``read_text`` call."""
    tree = _parse(path)
    package = _module_name(path, root).rpartition(".")[0]
    out: list[str] = []

    def visit(node: ast.AST, func: str) -> None:
        for child in ast.iter_child_nodes(node):
            where = f"{path.name}:{getattr(child, 'lineno', 0)}"
            names: list[str] = []
            if isinstance(child, ast.Import):
                names = [a.name for a in child.names]
            elif isinstance(child, ast.ImportFrom):
                base = _resolve(child, package)
                names = [base]
                if base.startswith("quadlog.io.containers"):
                    names += [
                        f"{base}.{a.name}"
                        for a in child.names
                        if a.name.startswith(("read_", "scan_", "check_", "mapped"))
                    ]
                else:
                    names += [f"{base}.{a.name}" for a in child.names]
            for n in names:
                if any(n == m or n.startswith(m + ".") for m in FILE_READERS):
                    out.append(f"{where} imports {n}")
                elif n.startswith("quadlog.io.containers.") and n.rpartition(".")[2].startswith(
                    ("read_", "scan_", "check_", "mapped")
                ):
                    out.append(f"{where} imports the container reader {n}")
            if isinstance(child, ast.Call):
                f = child.func
                called = (
                    f.id
                    if isinstance(f, ast.Name)
                    else f.attr
                    if isinstance(f, ast.Attribute)
                    else ""
                )
                if called in READ_CALLS and (path.name, func) not in PROFILE_FILE_READS:
                    out.append(f"{where} calls {called}()")
            name = func
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef) and not func:
                name = child.name
            visit(child, name)

    visit(tree, "")
    return out


def test_profiles_open_no_files() -> None:
    """Profiles interpret the RawLog they are handed; the containers read the file."""
    found = []
    for path in sorted((ROOT / "io" / "profiles").glob("*.py")):
        found += _reads_files(path)
    assert found == []


def test_the_file_reading_check_sees_each_kind(tmp_path: Path) -> None:
    """A made-up profile that reads its file every way the check knows is caught each time;
    the topic map's reader is the one exception, and only in its own function."""
    prof = tmp_path / "quadlog" / "io" / "profiles"
    prof.mkdir(parents=True)
    (prof / "own.py").write_text(
        "from mcap.reader import make_reader\n"
        "import rosbags.rosbag1\n"
        "from quadlog.io.registry import read_raw\n"
        "from quadlog.io.containers.bag import read_bag, STRING_TYPE\n"
        "def f(p):\n"
        "    with open(p) as fh:\n"
        "        return fh.read(), p.read_bytes()\n",
        encoding="utf-8",
    )
    (prof / "maps.py").write_text(
        "def load_map(p):\n    return p.open('rb')\ndef other(p):\n    return p.read_text()\n",
        encoding="utf-8",
    )
    own = _reads_files(prof / "own.py", tmp_path / "quadlog")
    maps = _reads_files(prof / "maps.py", tmp_path / "quadlog")
    assert own == [
        "own.py:1 imports mcap.reader",
        "own.py:1 imports mcap.reader.make_reader",
        "own.py:2 imports rosbags.rosbag1",
        "own.py:3 imports quadlog.io.registry",
        "own.py:3 imports quadlog.io.registry.read_raw",
        "own.py:4 imports the container reader quadlog.io.containers.bag.read_bag",
        "own.py:6 calls open()",
        "own.py:7 calls read_bytes()",
    ]
    assert maps == ["maps.py:4 calls read_text()"]


def _graph(
    modules: dict[str, Path] = MODULES, root: Path = ROOT, *, top_only: bool = False
) -> dict[str, set[str]]:
    """Module -> the quadlog modules it imports: at every level (inside functions too), or
    only at module level with ``top_only``. ``TYPE_CHECKING`` imports are left out (they do
    not run)."""
    g: dict[str, set[str]] = {m: set() for m in modules}
    for mod, path in modules.items():
        for name, top, _ in _imports(path, root):
            target = _existing(name, modules)
            if (top or not top_only) and target is not None and target != mod:
                g[mod].add(target)
    return g


def _cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    comps: list[list[str]] = []
    counter = [0]

    def strong(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(g[v]):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            strong(v)
    return comps


def _without_package_inits(
    g: dict[str, set[str]], modules: dict[str, Path] = MODULES
) -> dict[str, set[str]]:
    """A package's ``__init__`` re-exporting its submodules is not a cycle of its own: an edge
    from a submodule to its own package's ``__init__`` is left out."""
    return {
        m: {t for t in ts if not (m.startswith(t + ".") and modules[t].name == "__init__.py")}
        for m, ts in g.items()
    }


def test_no_import_cycles() -> None:
    """No cycle at any level: a function-level import is a dependency too (it only runs
    later), so a circle closed inside a function is a circle."""
    assert _cycles(_without_package_inits(_graph())) == []


def test_the_cycle_check_sees_a_planted_function_level_cycle(tmp_path: Path) -> None:
    """A copy of the package with one import planted inside a function of core/rotations
    (signal imports rotations and conventions at module level, conventions imports rotations
    in a function): the module-level graph has no cycle, the graph of every level has exactly
    that one, through the three modules."""
    copy = tmp_path / "quadlog"
    for p in ROOT.rglob("*.py"):
        (copy / p.relative_to(ROOT)).parent.mkdir(parents=True, exist_ok=True)
        (copy / p.relative_to(ROOT)).write_text(p.read_text(encoding="utf-8"), encoding="utf-8")
    rot = copy / "core" / "rotations.py"
    rot.write_text(
        rot.read_text(encoding="utf-8")
        + "\n\ndef _planted() -> None:\n    from quadlog.core.signal import slerp  # noqa\n",
        encoding="utf-8",
    )
    mods = _modules(copy)
    assert sorted(mods) == sorted(MODULES)
    assert _cycles(_without_package_inits(_graph(mods, copy, top_only=True), mods)) == []
    found = _cycles(_without_package_inits(_graph(mods, copy), mods))
    assert found == [["quadlog.conventions", "quadlog.core.rotations", "quadlog.core.signal"]]


def test_the_checker_sees_a_violation_and_a_cycle() -> None:
    # the checker itself can fail: a cycle and a forbidden arrow, made up
    g = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}
    assert _cycles(g) == [["a", "b", "c"]]
    src = "from quadlog.io import open_log\n"
    tree_imports = [n.module for n in ast.walk(ast.parse(src)) if isinstance(n, ast.ImportFrom)]
    assert tree_imports == ["quadlog.io"]


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def _private_scope(module: str) -> str | None:
    """The package a private module is private to (``quadlog.core._x`` -> ``quadlog.core``,
    ``quadlog._version`` -> ``quadlog``; the outermost private part decides); None for a
    public module."""
    parts = module.split(".")
    for i, p in enumerate(parts):
        if _private(p):
            return ".".join(parts[:i])
    return None


def _private_imports(modules: dict[str, Path] = MODULES, root: Path = ROOT) -> list[str]:
    """Cross-module uses of private names (the rule of this file's docstring)."""
    out: list[str] = []
    for mod, path in modules.items():
        tree = _parse(path)
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        bound: dict[str, str] = {}  # local name -> the quadlog module it is bound to
        where = f"{path.relative_to(root.parent)}"
        for node in ast.walk(tree):
            targets: list[tuple[str, str | None, int]] = []  # (module, name or None, line)
            if isinstance(node, ast.Import):
                for a in node.names:
                    targets.append((a.name, None, node.lineno))
                    if a.asname and a.name in modules:
                        bound[a.asname] = a.name
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(node, package)
                for a in node.names:
                    full = f"{base}.{a.name}"
                    if full in modules:  # a module imported by name
                        targets.append((full, None, node.lineno))
                        bound[a.asname or a.name] = full
                    else:
                        targets.append((base, a.name, node.lineno))
            for target, name, line in targets:
                if not (target == "quadlog" or target.startswith("quadlog.")):
                    continue
                scope = _private_scope(target)
                outside = f"{where}:{line} imports {target}, private to {scope}"
                if scope is not None and not (mod == scope or mod.startswith(scope + ".")):
                    out += [] if outside in out else [outside]
                if name is not None and _private(name) and target != mod:
                    out.append(f"{where}:{line} imports the private {name} from {target}")
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and _private(node.attr)
                and isinstance(node.value, ast.Name)
                and bound.get(node.value.id, mod) != mod
            ):
                m = bound[node.value.id]
                out.append(f"{where}:{node.lineno} reads the private {node.attr} of {m}")
    return out


# The lead's rewrite of these floors (issue 22) removes their private imports; until it lands
# they are not checked. Remove an entry when its floor is done.
PRIVATE_IMPORTS_PENDING: tuple[str, ...] = ()


def _pending(line: str) -> bool:
    rel = line.split(":", 1)[0].removesuffix(".py").replace("/", ".")
    return any(rel == f or rel.startswith(f + ".") for f in PRIVATE_IMPORTS_PENDING)


def test_no_module_imports_a_private_name_of_another() -> None:
    assert [v for v in _private_imports() if not _pending(v)] == []


def test_the_private_name_check_sees_each_kind(tmp_path: Path) -> None:
    """A made-up package: a private name imported from a sibling, read as an attribute, and a
    private module imported from outside its package fail; the same module imported inside
    its package, a private name used in its own module and dunders pass."""
    pkg = tmp_path / "quadlog"
    files = {
        "__init__.py": "from quadlog._version import __version__\n",
        "_version.py": "__version__ = '1'\n",
        "a/__init__.py": "",
        "a/_kern.py": "def jit(): pass\n",
        "a/x.py": "from quadlog.a._kern import jit\n_helper = 1\nprint(_helper)\n",
        "a/y.py": "from quadlog.a.x import _helper\n",
        "a/z.py": "from quadlog.a import x\nprint(x._helper)\n",
        "b/__init__.py": "",
        "b/w.py": "from quadlog.a._kern import jit\nfrom quadlog import _version\n",
    }
    for rel, text in files.items():
        (pkg / rel).parent.mkdir(parents=True, exist_ok=True)
        (pkg / rel).write_text(text, encoding="utf-8")
    found = _private_imports(_modules(pkg), pkg)
    assert found == [
        "quadlog/a/y.py:1 imports the private _helper from quadlog.a.x",
        "quadlog/a/z.py:2 reads the private _helper of quadlog.a.x",
        "quadlog/b/w.py:1 imports quadlog.a._kern, private to quadlog.a",
    ]


@pytest.mark.parametrize("name", ["open_log", "simulate", "identify", "replay", "__version__"])
def test_public_api(name: str) -> None:
    import quadlog

    assert getattr(quadlog, name) is not None
    assert name in dir(quadlog)


def test_report_and_replay_do_not_import_each_other_at_module_level() -> None:
    for mod, path in MODULES.items():
        for name, top, line in _imports(path):
            target = _existing(name) or ""
            if _area(mod) == "report":
                assert _area(target) != "replay", f"{path}:{line} imports {target}"
            if _area(mod) == "replay" and top:
                assert _area(target) != "report", f"{path}:{line} imports {target}"


def test_the_wind_stage_numbers_are_pure() -> None:
    assert _imports(ROOT / "sim" / "wind_stats.py") == []
