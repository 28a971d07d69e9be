"""DataFlash read speed: quadlog's reader beside pymavlink's ``DFReader``, on the same files, in
one run.

For every ``.BIN`` in ``../shared/data/ardupilot`` (or the files given), in this process:

1. ``DFReader``: ``DFReader_binary(path)`` (its indexing pass, with the compiled ``dfindexer``
   when pymavlink has it) and then ``recv_msg()`` until the end, the way its users read a log
   (``mavlogdump``, MAVExplorer); ``--fields`` also reads every field of every message
   (``to_dict()``), which is what turning a log into columns costs with it;
2. quadlog ``read_dataflash(path)``: every message type decoded into numpy columns (scaled as
   DFReader scales them), with the metadata (parameters, units, messages).

quadlog is timed warm (best of ``--repeat``, after one read that loads the compiled walk from
numba's cache); its first read in the process, which pays numba's start-up, is printed beside.
Each line gives records/s for both and the ratio; the last line the ratio over all files
(total DFReader time over total quadlog time). Target (issue 24): at least 20x. The machine is
shared: compare the ratios, measured in the same run, rather than absolute times.

    .venv/bin/python benchmarks/bench_dataflash.py [--fields] [--repeat 3] [FILE.BIN ...]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data" / "ardupilot"


def _dfreader(path: Path, fields: bool) -> tuple[float, int]:
    from pymavlink import DFReader

    t0 = time.perf_counter()
    with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
        reader = DFReader.DFReader_binary(str(path))
        n = 0
        while True:
            m = reader.recv_msg()
            if m is None:
                break
            if fields:
                m.to_dict()
            n += 1
    return time.perf_counter() - t0, n


def _quadlog(path: Path) -> tuple[float, int]:
    from quadlog.io.containers.dataflash import read_dataflash

    t0 = time.perf_counter()
    raw = read_dataflash(path)
    return time.perf_counter() - t0, raw.message_count()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="*", type=Path)
    ap.add_argument("--fields", action="store_true", help="DFReader also reads every field")
    ap.add_argument("--repeat", type=int, default=3, help="quadlog: best of N warm reads")
    args = ap.parse_args()
    files = args.files or sorted(DATA.glob("*.BIN"))
    if not files:
        raise SystemExit(f"no .BIN files (looked in {DATA})")
    t_first, _ = _quadlog(files[0])
    print(f"quadlog first read in this process (numba start-up, cached walk): {t_first:.3f} s")
    peer = "DFReader recv_msg + to_dict" if args.fields else "DFReader recv_msg"
    print(f"{'file':32s} {'records':>8s} {peer + ' s':>28s} {'quadlog s':>10s} {'ratio':>7s}")
    tot_ref = tot_q = 0.0
    for path in files:
        t_ref, n_ref = _dfreader(path, args.fields)
        t_q = min(_quadlog(path)[0] for _ in range(max(1, args.repeat)))
        n_q = _quadlog(path)[1]
        if n_q != n_ref:
            raise SystemExit(f"{path.name}: quadlog read {n_q} records, DFReader {n_ref}")
        tot_ref += t_ref
        tot_q += t_q
        print(
            f"{path.name:32s} {n_ref:8d} {t_ref:28.3f} {t_q:10.4f} {t_ref / t_q:6.1f}x"
            f"   ({n_ref / t_ref / 1e3:.0f} k vs {n_q / t_q / 1e6:.2f} M records/s)"
        )
    print(f"{'all files':32s} {'':8s} {tot_ref:28.3f} {tot_q:10.4f} {tot_ref / tot_q:6.1f}x")


if __name__ == "__main__":
    main()
