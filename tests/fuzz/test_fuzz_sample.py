"""A fixed-seed sample of the fuzzing harness (``harness.py`` beside this file), in the suite.

Every case: no data loss, no write outside ``out/``, no hang, no internal error, no traceback,
a refusal in one line, JSON that is JSON. The sample covers each byte mutator on each seed
format, the semantic mutations of valid tables, the special files and every bad configuration
file; the full run (thousands of cases) is ``python tests/fuzz/harness.py --cases 2000``.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.fuzz import harness

# a pool of worker processes, each case run against a time budget
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> list[harness.Result]:
    tmp = tmp_path_factory.mktemp("fuzz")
    # the fixed cases (special files, configs, options) plus 40 drawn ones
    cases = harness.generate(0, seed=20261216, tmp=tmp, with_shared=False)
    n_fixed = len(cases)
    cases = harness.generate(n_fixed + 40, seed=20261216, tmp=tmp, with_shared=False)
    # the budget ends a hang; a case takes seconds even on a loaded machine
    return harness.run_cases(cases, workers=2, timeout=240.0)


def test_no_case_breaks_the_promise(results: list[harness.Result]) -> None:
    bad = [f"{r.outcome}: {r.case}: {r.detail}" for r in results if r.outcome in harness.FAILURES]
    assert bad == [], "\n".join(bad)


def test_the_sample_exercises_both_answers(results: list[harness.Result]) -> None:
    outcomes = {r.outcome for r in results}
    assert {"ok", "refused"} <= outcomes  # the harness can tell a good input from a bad one
    assert len(results) >= 80


def test_the_classifier_catches_what_it_must(tmp_path: Path) -> None:
    """The harness itself can fail: a case that overwrites its input, one that writes beside
    its directory, and one that never ends are classified as such."""
    box = tmp_path / "c" / "box"
    case = harness.Case("x", "info", [], {"log.mcap": b"abc"})
    harness._prepare(case, box)
    before = (harness._tree(box / "in"), sorted(p.name for p in box.parent.iterdir()))
    (box / "in" / "log.mcap").write_bytes(b"changed")
    assert harness.Pool._classify(case, box, 0, "", "", "", before, tmp_path)[0] == "data_loss"
    (box / "in" / "log.mcap").write_bytes(b"abc")
    (box.parent / "ESCAPED").write_text("x")
    assert harness.Pool._classify(case, box, 0, "", "", "", before, tmp_path)[0] == "outside_write"
    (box.parent / "ESCAPED").unlink()
    assert harness.Pool._classify(case, box, 2, "", "a\nb\n", "", before, tmp_path)[0] == (
        "long_refusal"
    )
    js = harness.Case("j", "info", [], {}, json=True)
    assert harness.Pool._classify(js, box, 0, "NaN", "", "", before, tmp_path)[0] == "bad_json"
    hang = harness.Case("h", "info", ["info", "/dev/null"], {})
    pool = harness.Pool(1, timeout=0.5, memory=2**40, startup=0.0)
    (tmp_path / "r").mkdir()
    # a worker that is busy past the budget: sleep in the command by a monkeypatched CLI is not
    # possible across processes, so the budget is tested with a timeout shorter than start-up
    # (a worker not waited for: its start-up counts against its first case)
    res = pool.run([hang], tmp_path / "r")
    assert res[0].outcome == "hang"
