"""What a user waits for before any work: ``quadlog --version``, ``quadlog info`` and
``quadlog identify`` on the shared PX4 ULogs, and the fixed cost of the first ``open_log`` in a
process (imports and loading the compiled kernels) on a 1 M-message ROS 2 MCAP and on a
ULog, each in a new process, BEFORE (``--before``, default the main branch at 68375e4) and
AFTER (this tree) taking turns round after round, with the import-time breakdown
(``python -X importtime``) of ``info`` and of the first ``open_log``.

The first ``open_log``'s fixed cost is the first call's time (``import quadlog`` included)
minus the second call's on the same file in the same process (``cache=False``: both read the
file). Every run uses warm compile caches (one untimed round fills them) and a new log cache,
so ``identify`` reads its log. Each figure is the wall time and the CPU time of the process
(medians of the rounds): on a loaded machine the wall time is several times the CPU time, the
CPU time barely moves, and the targets are then checked on it. Targets (issue 26): the fixed
cost of the first ``open_log`` below 0.5 s, ``info`` on a ULog under 0.8 s, ``--version``
under 0.2 s.

    .venv/bin/python benchmarks/bench_startup.py              # 3 rounds, about 3 min
    .venv/bin/python benchmarks/bench_startup.py --rounds 1 --messages 200000
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from revisions import BEFORE_REV, REPO, Tree, load, run, trees

ULOGS = REPO.parent / "shared" / "data" / "ulog"
INFO_LOG = "fsyrh_octo_log123.ulg"  # the 56 s ULog of the table
TARGET_FIXED_S = 0.5
TARGET_INFO_S = 0.8
TARGET_VERSION_S = 0.2

# the first and the second open_log of one file in one process, as JSON
_PROBE = """
import json, sys, time
t0, c0 = time.perf_counter(), time.process_time()
import quadlog
kw = {}
if sys.argv[1].endswith(".mcap"):
    from quadlog.io.profiles import TopicMap
    kw["tmap"] = TopicMap({"pose": "/odom", "velocity": "/odom", "imu": "/imu"}, "enu", "flu",
                          align={"frame_check": False})
quadlog.open_log(sys.argv[1], cache=False, **kw)
t1, c1 = time.perf_counter(), time.process_time()
quadlog.open_log(sys.argv[1], cache=False, **kw)
t2, c2 = time.perf_counter(), time.process_time()
print(json.dumps({"first": t1 - t0, "second": t2 - t1, "first_cpu": c1 - c0,
                  "second_cpu": c2 - c1, "numba": "numba" in sys.modules,
                  "scipy": "scipy" in sys.modules, "pandas": "pandas" in sys.modules,
                  "pyarrow": "pyarrow" in sys.modules}))
"""


def _mcap(n: int) -> Path:
    """The Odometry + Imu MCAP of ``bench_ingest.py`` with ``n`` messages, kept between runs."""
    from bench_ingest import generate

    folder = Path(tempfile.gettempdir()) / "quadlog-bench-startup"
    folder.mkdir(exist_ok=True)
    path = folder / f"odom_imu_{n}.mcap"
    if not path.is_file():
        print(f"  generating {path} ({n:,} messages) ...", file=sys.stderr)
        part = path.with_suffix(f".part{os.getpid()}")
        generate(part, n)
        part.rename(path)
    return path


def _importtime(tree: Tree, args: list[str], scratch: Path) -> tuple[float, dict[str, float]]:
    """(total import seconds, self seconds per top-level package) of ``python -X importtime
    ARGS`` against ``tree``."""
    res = run(tree, ["-X", "importtime", *args], tree.env(QUADLOG_CACHE_DIR=str(scratch)))
    per: dict[str, float] = defaultdict(float)
    total = 0.0
    for line in res.stderr.splitlines():
        parts = line.split("|")
        if not line.startswith("import time:") or len(parts) != 3 or "self [us]" in line:
            continue
        self_us, cum_us, name = int(parts[0].split(":")[1]), int(parts[1]), parts[2]
        per[name.strip().split(".")[0]] += self_us / 1e6
        if len(name) - len(name.lstrip(" ")) == 1:  # a top-level import: its cumulative time
            total += cum_us / 1e6
    return total, dict(per)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", default=BEFORE_REV, help="revision or source tree (BEFORE)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--messages", type=int, default=1_000_000, help="messages of the MCAP")
    ap.add_argument("--json", action="store_true", help="the figures as one JSON object")
    a = ap.parse_args(argv)
    if not ULOGS.is_dir():
        raise SystemExit(f"the shared ULogs are not at {ULOGS}")
    ulogs = sorted(ULOGS.glob("*.ulg"))
    # the table on stdout, or on stderr with --json (then one JSON object on stdout)
    out = sys.stderr if a.json else sys.stdout

    def say(text: str) -> None:
        print(text, file=out, flush=True)

    load_start = load()
    print(f"quadlog start-up, {load_start}", file=sys.stderr)
    mcap = _mcap(a.messages)
    with tempfile.TemporaryDirectory(prefix="quadlog-bench-startup-") as tmp:
        scratch = Path(tmp)
        pair = trees(a.before, scratch)
        counter = iter(range(1_000_000))

        def fresh(tree: Tree) -> dict[str, str]:  # a new log cache for every run
            return tree.env(QUADLOG_CACHE_DIR=str(scratch / f"cache{next(counter)}"))

        cmds: dict[str, list[str]] = {"--version": ["-m", "quadlog", "--version"]}
        for log in ulogs:
            cmds[f"info {log.name}"] = ["-m", "quadlog", "info", str(log), "--json"]
        for log in ulogs:
            cmds[f"identify {log.name}"] = ["-m", "quadlog", "identify", str(log), "--json"]
        probes = {
            f"first open_log, MCAP {a.messages:,} msgs": str(mcap),
            f"first open_log, {INFO_LOG}": str(ULOGS / INFO_LOG),
        }
        times: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
        cpus: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
        modules: dict[str, dict[str, dict[str, bool]]] = defaultdict(dict)
        answers: dict[str, dict[str, str]] = defaultdict(dict)
        for rnd in range(a.rounds + 1):  # round 0 fills the compile caches, untimed
            for tree in pair if rnd % 2 == 0 else pair[::-1]:
                for name, args in cmds.items():
                    res = run(tree, args, fresh(tree))
                    if res.returncode not in (0, 2):
                        raise SystemExit(f"{tree.label}: {name} failed:\n{res.stderr[-2000:]}")
                    answers[name][tree.label] = res.stdout
                    if rnd:
                        times[name][tree.label].append(res.wall)
                        cpus[name][tree.label].append(res.cpu)
                for name, path in probes.items():
                    res = run(tree, ["-c", _PROBE, path], fresh(tree))
                    if res.returncode != 0:
                        raise SystemExit(f"{tree.label}: {name} failed:\n{res.stderr[-2000:]}")
                    got = json.loads(res.stdout)
                    modules[name][tree.label] = {
                        k: got[k] for k in ("numba", "scipy", "pandas", "pyarrow")
                    }
                    if rnd:
                        fixed, second = name + ": fixed cost", name + ": second call"
                        times[fixed][tree.label].append(got["first"] - got["second"])
                        times[second][tree.label].append(got["second"])
                        cpus[fixed][tree.label].append(got["first_cpu"] - got["second_cpu"])
                        cpus[second][tree.label].append(got["second_cpu"])
        breakdown = {
            what: {t.label: _importtime(t, args, scratch / "it") for t in pair}
            for what, args in (
                (f"quadlog info {INFO_LOG}", cmds[f"info {INFO_LOG}"]),
                ("first open_log (MCAP)", ["-c", _PROBE, str(mcap)]),
            )
        }
    load_end = load()

    before, after = (t.label for t in pair)
    say(f"quadlog start-up: BEFORE = {before}, AFTER = {after}")
    say(f"  {load_start} at the start, {load_end} at the end; {a.rounds} rounds, medians")
    say(
        "  wall s (median of the rounds) and CPU s of the process (median), BEFORE -> AFTER;"
        " the targets are checked on the CPU time when the machine is loaded (load > 1.5)"
    )
    say(f"  {'':52s} {'BEFORE wall/CPU':>17s}  {'AFTER wall/CPU':>17s}  CPU ratio")
    loaded = os.getloadavg()[0] > 1.5
    limits = {f"info {INFO_LOG}": TARGET_INFO_S, "--version": TARGET_VERSION_S}
    for name, by in times.items():
        med = {lbl: statistics.median(v) for lbl, v in by.items()}
        cpu = {lbl: statistics.median(v) for lbl, v in cpus[name].items()}
        limit = TARGET_FIXED_S if name.endswith("fixed cost") else limits.get(name)
        target = ""
        if limit is not None:
            seen = cpu[after] if loaded else med[after]
            target = f"  [{'PASS' if seen < limit else 'FAIL'} < {limit} s]"
        say(
            f"  {name:52s} {med[before]:7.2f} /{cpu[before]:6.2f}   {med[after]:7.2f} /"
            f"{cpu[after]:6.2f}   {cpu[after] / cpu[before]:5.2f}{target}"
        )
    same = [n for n, by in answers.items() if n != "--version" and by[before] == by[after]]
    say(f"  JSON answers byte-identical BEFORE and AFTER: {len(same)} of {len(answers) - 1}")
    for name, by in modules.items():
        for label in (before, after):
            loaded = [k for k, v in by[label].items() if v]
            say(
                f"  {name}, {label[:6]}: imports {', '.join(loaded) or 'none of numba, scipy, pandas, pyarrow'}"
            )
    for what, by in breakdown.items():
        say(f"  import time of {what} (self time per top-level package):")
        tops: set[str] = set()
        for _total, per in by.values():
            tops |= set(sorted(per, key=per.get, reverse=True)[:8])
        for top in sorted(tops, key=lambda k: -max(by[lbl][1].get(k, 0.0) for lbl in by)):
            b_s, a_s = by[before][1].get(top, 0.0), by[after][1].get(top, 0.0)
            say(f"      {top:24s} {b_s:6.3f} s  {a_s:6.3f} s")
        say(f"      {'all imports':24s} {by[before][0]:6.3f} s  {by[after][0]:6.3f} s")
    if a.json:
        result = {
            "load_start": load_start,
            "load_end": load_end,
            "times": {n: dict(by) for n, by in times.items()},
            "cpu": {n: dict(by) for n, by in cpus.items()},
            "modules": modules,
            "import_breakdown": breakdown,
        }
        print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
