"""The documentation is current: docs/commands/*.md is what docs/generate.py writes from the
command line today, every command has its page and the README its line, and the facts the
README and docs/ state are the code's (the test command, the first ULog's numbers, the Python
example, the Dask settings, the links)."""

from __future__ import annotations

import enum
import importlib.util
import re
import types
from pathlib import Path
from typing import Annotated, Any

import pytest
import typer

from quadlog.cli import app
from tests.paths import SHARED_DATA

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"
COMMANDS = DOCS / "commands"
README = REPO / "README.md"
FIRST_ULOG = SHARED_DATA / "ulog" / "fsyrh_octo_log123.ulg"  # the README's flight.ulg


def _generator() -> types.ModuleType:
    spec = importlib.util.spec_from_file_location("docs_generate", DOCS / "generate.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


gen = _generator()


def test_the_committed_command_pages_are_what_the_generator_writes(tmp_path: Path) -> None:
    gen.write_pages(tmp_path, app)
    fresh = {p.name: p.read_text("utf-8") for p in tmp_path.glob("*.md")}
    committed = {p.name: p.read_text("utf-8") for p in COMMANDS.glob("*.md")}
    hint = "run `python docs/generate.py` and commit docs/commands/"
    assert sorted(committed) == sorted(fresh), hint
    stale = [name for name in fresh if committed[name] != fresh[name]]
    assert not stale, f"{', '.join(stale)} differ from the command line: {hint}"


def test_every_command_has_a_page_and_a_line_in_the_index() -> None:
    paths = gen.leaf_command_paths(app)
    assert ["quadlog", "batch", "identify"] in paths  # a group's commands are walked
    assert ["quadlog", "batch"] not in paths  # a group itself is no page
    index = (COMMANDS / "README.md").read_text("utf-8")
    for path in paths:
        name = gen.page_name(path)
        assert (COMMANDS / name).is_file(), f"{' '.join(path)} has no page docs/commands/{name}"
        assert f"]({name})" in index, f"the index does not link {name}"


def test_every_option_of_a_command_is_a_row_of_its_page() -> None:
    root = typer.main.get_command(app)
    cmd = root.get_command(root.context_class(root), "identify")  # type: ignore[attr-defined]
    assert cmd is not None
    page = (COMMANDS / "identify.md").read_text("utf-8")
    rows = [ln for ln in page.splitlines() if ln.startswith("| `-")]
    options = [p for p in cmd.params if p.param_type_name == "option"]
    assert len(rows) == len(options) + 1  # and --help
    for p in options:
        assert any(ln.startswith(f"| `{p.opts[0]}`") for ln in rows), p.opts[0]


# -- the generator on a small app of its own ---------------------------------------------


class Colour(enum.Enum):
    red = "red"
    dark_blue = "dark-blue"


SEED_OPTION = typer.Option("--seed", help="Noise seed.")  # a test changes its help


def _toy_app() -> typer.Typer:
    toy = typer.Typer(name="toy", help="A toy.", add_completion=False, rich_markup_mode=None)

    @toy.command()
    def paint(
        wall: Annotated[Path, typer.Argument(metavar="WALL", help="The wall to paint.")],
        output: Annotated[Path, typer.Option("-o", "--output", help="Where | to write.")],
        colour: Annotated[Colour, typer.Option("--colour", help="Paint colour.")] = Colour.red,
        seed: Annotated[int, SEED_OPTION] = 0,
        coats: Annotated[
            list[str] | None, typer.Option("--coat", metavar="NAME", help="A coat.")
        ] = None,
        dry: Annotated[bool, typer.Option("--dry/--wet", help="Dry run.")] = False,
        as_json: Annotated[bool, typer.Option("--json", help="JSON out.")] = False,
    ) -> None:
        """Paint a wall.

        The paint goes on in coats; the raw_* files
        stay.

        Example: toy paint kitchen -o out.png --colour dark-blue
        """

    sub = typer.Typer(help="Groups of walls.")
    toy.add_typer(sub, name="many")

    @sub.command("paint")
    def many_paint(walls: Annotated[list[str], typer.Argument(help="Walls.")]) -> None:
        """Paint many walls."""

    @toy.command()
    def other() -> None:
        """Another command, to keep the group a group."""

    return toy


def _row(page: str, option: str) -> list[str]:
    (line,) = [ln for ln in page.splitlines() if ln.startswith(f"| `{option}`")]
    cells = re.split(r"(?<!\\)\|", line)[1:-1]  # an escaped | stays in its cell
    return [c.strip() for c in cells]


def test_a_page_has_the_usage_summary_description_example_and_every_option() -> None:
    pages = gen.command_pages(_toy_app(), "toy")
    assert sorted(pages) == ["README.md", "many-paint.md", "other.md", "paint.md"]
    page = pages["paint.md"]
    lines = page.splitlines()
    assert lines[0] == "# toy paint"
    assert "Paint a wall." in lines
    assert "toy paint [OPTIONS] WALL" in lines
    assert "The paint goes on in coats; the raw\\_\\* files\nstay." in page
    assert "```sh\ntoy paint kitchen -o out.png --colour dark-blue\n```" in page
    assert "Example: toy" not in page  # the example is not also description
    assert _row(page, "--colour") == ["`--colour`", "`COLOUR`", "`red`", "Paint colour.",
                                      "`red`, `dark-blue`"]  # fmt: skip
    assert _row(page, "-o") == ["`-o`, `--output`", "`<path>`", "required",
                                "Where \\| to write.", ""]  # fmt: skip
    assert _row(page, "--seed") == ["`--seed`", "`<int>`", "`0`", "Noise seed.", ""]
    assert _row(page, "--coat") == ["`--coat`", "`NAME` (repeatable)", "", "A coat.", ""]
    assert _row(page, "--dry") == ["`--dry`, `--wet`", "", "`--wet`", "Dry run.", ""]
    assert _row(page, "--json") == ["`--json`", "", "off", "JSON out.", ""]
    assert "| `WALL` | The wall to paint. | yes |" in lines
    many = pages["many-paint.md"]
    assert "toy many paint [OPTIONS] WALLS..." not in many  # no options but --help
    assert "toy many paint WALLS..." in many.splitlines()
    index = pages["README.md"]
    assert "| [`toy paint`](paint.md) | Paint a wall. |" in index
    assert "| [`toy many paint`](many-paint.md) | Paint many walls. |" in index


def test_a_changed_help_text_changes_exactly_its_page_and_row(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    before = gen.command_pages(_toy_app(), "toy")
    monkeypatch.setattr(SEED_OPTION, "help", "Seed of the noise.")
    after = gen.command_pages(_toy_app(), "toy")
    assert [n for n in before if before[n] != after[n]] == ["paint.md"]
    a, b = before["paint.md"].splitlines(), after["paint.md"].splitlines()
    changed = [(x, y) for x, y in zip(a, b, strict=True) if x != y]
    assert changed == [
        ("| `--seed` | `<int>` | `0` | Noise seed. |  |",
         "| `--seed` | `<int>` | `0` | Seed of the noise. |  |")
    ]  # fmt: skip


def test_the_pages_do_not_depend_on_the_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("COLUMNS", "200")
    wide = gen.command_pages(app)
    monkeypatch.setenv("COLUMNS", "30")
    assert gen.command_pages(app) == wide


def test_writing_removes_the_page_of_a_command_that_is_gone(tmp_path: Path) -> None:
    (tmp_path / "gone.md").write_text("# toy gone\n")
    (tmp_path / "notes.txt").write_text("not a page\n")
    written = gen.write_pages(tmp_path, _toy_app(), "toy")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["README.md", "many-paint.md", "other.md", "paint.md", "notes.txt"]
    )
    assert len(written) == 4


# -- the README and docs/ ------------------------------------------------------------------


def test_the_readme_has_one_short_line_per_command_linking_its_page() -> None:
    readme = README.read_text("utf-8").splitlines()
    assert len(readme) <= 120, f"README.md has {len(readme)} lines"
    for path in gen.leaf_command_paths(app):
        link = f"(docs/commands/{gen.page_name(path)})"
        lines = [ln for ln in readme if link in ln]
        assert len(lines) == 1, f"README.md: {' '.join(path)} needs one line linking {link}"
        assert len(lines[0]) <= 100, f"README.md: {' '.join(path)}'s line is {len(lines[0])} long"


def test_the_readme_test_command_is_the_one_ci_runs() -> None:
    readme = README.read_text("utf-8")
    blocks = re.findall(r"```sh\n(.*?)```", readme, re.S)
    commands = [ln for b in blocks for ln in b.splitlines() if "pytest" in ln]
    assert commands == [".venv/bin/python -m pytest -q"]
    ci = (REPO / ".ci" / "run").read_text("utf-8").splitlines()
    # the default step runs exactly the README's command (the slow step adds -m slow)
    runs = [ln.strip() for ln in ci if "-m pytest" in ln and not ln.lstrip().startswith("#")]
    assert any(ln.endswith(commands[0] + " || rc=1") or ln == commands[0] for ln in runs), runs


_NUMBER = re.compile(r"(?<![\w.])-?\d+\.\d+|(?<![\w.])\d{3,}(?![\w.])")


def _readme_output(command: str) -> str:
    """What the README shows for ``$ quadlog COMMAND`` (up to the next ``$`` line)."""
    text = README.read_text("utf-8")
    start = text.index(f"$ quadlog {command}\n") + len(f"$ quadlog {command}\n")
    end = min(i for i in (text.find("\n$ ", start), text.find("```", start)) if i >= 0)
    return text[start:end]


@pytest.mark.data
def test_the_readme_first_ulog_numbers_are_the_commands_own(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Every number the README's "first ULog" shows is one the commands print today."""
    from typer.testing import CliRunner

    (tmp_path / "flight.ulg").symlink_to(FIRST_ULOG)
    monkeypatch.chdir(tmp_path)
    printed = {}
    for command in ("info flight.ulg", "identify flight.ulg --wind"):
        res = CliRunner().invoke(app, command.split())
        assert res.exit_code == 0, res.output
        printed[command] = res.output
        lines = _readme_output(command).splitlines()
        shown = _NUMBER.findall("\n".join(ln for ln in lines if "more topics" not in ln))
        assert len(shown) >= 3, shown  # the pattern finds the numbers it is meant to
        stale = sorted(set(shown) - set(_NUMBER.findall(res.output)))
        assert not stale, f"README.md's `quadlog {command}` shows numbers it no longer prints"
    info = _readme_output("info flight.ulg").splitlines()
    (columns,) = [ln for ln in info if ln.startswith("columns:")]
    assert columns in printed["info flight.ulg"].splitlines()
    # the elided topic rows: as many as the command prints
    (elided,) = [int(m) for ln in info for m in re.findall(r"\.\.\. (\d+) more topics", ln)]
    rows = [ln for ln in printed["info flight.ulg"].splitlines() if " px4/" in ln]
    shown_rows = [ln for ln in info if " px4/" in ln]
    assert len(rows) == len(shown_rows) + elided


@pytest.mark.data
def test_the_readme_python_example_runs_and_gives_the_readme_numbers(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (block,) = re.findall(r"```python\n(.*?)```", README.read_text("utf-8"), re.S)
    assert len(block.splitlines()) <= 10
    (tmp_path / "flight.ulg").symlink_to(FIRST_ULOG)
    monkeypatch.chdir(tmp_path)
    names: dict[str, Any] = {}
    exec(compile(block, "README.md", "exec"), names)
    d = names["res"].to_dict()
    shown = _readme_output("identify flight.ulg --wind")
    assert f"{d['d'][0]:.4f}" in shown and f"{d['d'][1]:.4f}" in shown
    assert d["d"][2] is None and "not determined" in shown  # gated alike in Python and console
    assert (tmp_path / "report.html").read_text("utf-8").startswith("<!")
    assert names["rec"].summary.startswith(("recommended: ", "keep current: "))


# -- docs/ ------------------------------------------------------------------------------


def test_the_dask_settings_in_the_paper_study_page_are_the_local_clusters_own() -> None:
    import yaml

    from quadlog.pipeline.executor import LOCAL_CLUSTER_CONFIG

    page = (DOCS / "paper-study.md").read_text("utf-8")
    (block,) = re.findall(r"```yaml\n(.*?)```", page, re.S)

    def flat(d: dict[str, Any], pre: str = "") -> dict[str, Any]:
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(flat(v, f"{pre}{k}.") if isinstance(v, dict) else {f"{pre}{k}": v})
        return out

    assert flat(yaml.safe_load(block)) == LOCAL_CLUSTER_CONFIG


def _markdown_files() -> list[Path]:
    return [README, *sorted(DOCS.glob("*.md")), *sorted(COMMANDS.glob("*.md"))]


@pytest.mark.parametrize("page", _markdown_files(), ids=lambda p: str(p.relative_to(REPO)))
def test_every_relative_link_names_a_file_of_the_repository(page: Path) -> None:
    text = re.sub(r"```.*?```", "", page.read_text("utf-8"), flags=re.S)
    targets = re.findall(r"\]\(([^)\s#]+)(?:#[^)]*)?\)", text)
    missing = [t for t in targets if "://" not in t and not (page.parent / t).exists()]
    assert not missing, f"{page.relative_to(REPO)} links to missing files: {missing}"
