"""How loosely the package's functions are typed: the ``Any`` in function signatures.

Every ``quadlog/**/*.py`` is walked with ``ast``; each function's parameter annotations
(positional, keyword-only, ``*args``, ``**kwargs``) and return annotation are searched for
``Any`` (``Any``, ``typing.Any``, inside subscripts such as ``dict[str, Any]``, and inside
string annotations such as ``"list[Any]"``). A name that is a module-level alias of a type
holding ``Any`` (``JSON = dict[str, Any]``, ``JSON: TypeAlias = ...``, imported from another
quadlog module or not) counts as the ``Any`` its definition holds, so renaming ``Any`` does
not lower the count.
"""

from __future__ import annotations

import ast
from collections import Counter
from pathlib import Path

from tests.paths import REPO

ROOT = REPO / "quadlog"
LIMIT = 100


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _absolute(node: ast.ImportFrom, package: str) -> str:
    base = node.module or ""
    if node.level:
        anchor = package.split(".")
        anchor = anchor[: len(anchor) - node.level + 1]
        base = ".".join([*anchor, base]) if base else ".".join(anchor)
    return base


class _Module:
    """One module's type aliases (name -> the annotation expression) and imported names."""

    def __init__(self, path: Path, root: Path) -> None:
        self.path = path
        self.name = _module_name(path, root)
        package = self.name if path.name == "__init__.py" else self.name.rpartition(".")[0]
        self.tree = ast.parse(path.read_text(encoding="utf-8"))
        self.aliases: dict[str, ast.expr] = {}
        self.imported: dict[str, tuple[str, str]] = {}  # local name -> (module, name)
        for node in ast.walk(self.tree):
            if isinstance(node, ast.ImportFrom):
                base = _absolute(node, package)
                for a in node.names:
                    self.imported[a.asname or a.name] = (base, a.name)
        for node in self.tree.body:
            if isinstance(node, ast.Assign) and len(node.targets) == 1:
                target = node.targets[0]
                if isinstance(target, ast.Name):
                    self.aliases[target.id] = node.value
            elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                if node.value is not None and "TypeAlias" in ast.unparse(node.annotation):
                    self.aliases[node.target.id] = node.value
            elif type(node).__name__ == "TypeAlias":  # ``type X = ...`` (Python 3.12)
                name, value = getattr(node, "name"), getattr(node, "value")  # noqa: B009
                if isinstance(name, ast.Name) and isinstance(value, ast.expr):
                    self.aliases[name.id] = value


class _Counter:
    def __init__(self, modules: dict[str, _Module]) -> None:
        self.modules = modules

    def count(
        self, node: ast.expr | None, module: _Module, seen: frozenset[str] = frozenset()
    ) -> int:
        """The ``Any`` an annotation expression holds, aliases and string annotations resolved."""
        if node is None:
            return 0
        if isinstance(node, ast.Attribute):
            return 1 if node.attr == "Any" else 0
        if isinstance(node, ast.Name):
            return self._name(node.id, module, seen)
        if isinstance(node, ast.Constant):
            if not isinstance(node.value, str):
                return 0
            try:
                parsed = ast.parse(node.value.strip(), mode="eval").body
            except SyntaxError:
                return 0
            return self.count(parsed, module, seen)
        if isinstance(node, ast.Subscript) and ast.unparse(node.value).endswith("Literal"):
            return 0  # Literal["Any"] is a string, not a type
        if isinstance(node, ast.Subscript) and ast.unparse(node.value).endswith("Annotated"):
            first = node.slice.elts[0] if isinstance(node.slice, ast.Tuple) else node.slice
            return self.count(first, module, seen)  # the metadata after the type is no type
        return sum(
            self.count(child, module, seen)
            for child in ast.iter_child_nodes(node)
            if isinstance(child, ast.expr)
        )

    def _name(self, name: str, module: _Module, seen: frozenset[str]) -> int:
        if name == "Any":
            return 1
        key = f"{module.name}.{name}"
        if key in seen:
            return 0
        if name in module.aliases:
            return self.count(module.aliases[name], module, seen | {key})
        if name in module.imported:
            source, original = module.imported[name]
            if source in ("typing", "typing_extensions"):
                return 1 if original == "Any" else 0  # ``from typing import Any as A``
            other = self.modules.get(source)
            if other is not None:
                return self._name(original, other, seen | {key})
        return 0


def any_in_signatures(root: Path = ROOT) -> Counter[Path]:
    """The number of ``Any`` in function signatures, per file under ``root``."""
    modules = {m.name: m for m in (_Module(p, root) for p in sorted(root.rglob("*.py")))}
    counter = _Counter(modules)
    per_file: Counter[Path] = Counter()
    for module in modules.values():
        for node in ast.walk(module.tree):
            if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            a = node.args
            params = [*a.posonlyargs, *a.args, *a.kwonlyargs]
            params += [p for p in (a.vararg, a.kwarg) if p is not None]
            n = sum(counter.count(p.annotation, module) for p in params)
            n += counter.count(node.returns, module)
            if n:
                per_file[module.path] += n
    return per_file


def test_fewer_than_100_any_in_signatures() -> None:
    per_file = any_in_signatures()
    total = sum(per_file.values())
    worst = ", ".join(f"{p.relative_to(REPO)}: {n}" for p, n in per_file.most_common(10))
    assert total < LIMIT, f"{total} Any in function signatures (limit {LIMIT}); worst: {worst}"


def test_the_count_sees_each_kind(tmp_path: Path) -> None:
    pkg = tmp_path / "quadlog"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "types.py").write_text(
        "from typing import Any, TypeAlias\n"
        "Payload = dict[str, Any]\n"
        "Nested: TypeAlias = list[Payload]\n"
        "Clean = dict[str, object]\n"
    )
    (pkg / "sub" / "user.py").write_text(
        "import typing\n"
        "from typing import Annotated, Any, Literal\n"
        "from .types import Nested as N, Payload, Clean\n"
        "def a(x: Any, *args: Any, y: 'dict[str, Any]' = {}, **kw: typing.Any) -> list[Any]: ...\n"
        "def b(p: Payload, q: N) -> Clean: ...\n"
        "class C:\n"
        "    async def m(self, /, z: 'Payload') -> None: ...\n"
        "def clean(x: object, y: dict[str, object]) -> Literal['Any', 'a b']: ...\n"
        "def meta(x: Annotated[int, 'Any'], y: Annotated['Any', 'x']) -> None: ...\n"
        "from typing import Any as Anything\n"
        "def renamed(x: Anything) -> None: ...\n"
    )
    per_file = any_in_signatures(pkg)
    assert per_file == {pkg / "sub" / "user.py": 5 + 2 + 1 + 1 + 1}
