"""Which samples a figure draws when a pixel holds many: decimation that keeps every extreme.

A report's panel is about a thousand pixels wide; a one-hour log at 100 Hz has 360,000
samples per curve, so a pixel column holds hundreds of them. Drawing every sample costs time
and memory and shows nothing more; drawing every k-th (a stride) loses the peaks between the
kept samples and aliases a periodic signal. These functions choose, per pixel-sized bucket,
the samples that decide what the pixels show:

- :func:`minmax_indices`, for lines over time: in each of ``buckets`` equal-width buckets of x
  the first, the last, the lowest and the highest sample of every curve (and the first NaN,
  so that a gap stays a gap). The line through them covers, in each bucket, exactly the range
  the full line covers: its minimum and maximum per bucket are the data's.
- :func:`cell_indices`, for dots: one sample of every occupied cell of a ``cells x cells``
  grid over the data's range, so every dot position (the extremes among them) is drawn at
  pixel resolution and the cloud keeps its interior.
- :func:`segment_indices`, for a path in the plane (a top view): the path's segments between
  cells of such a grid, each drawn once, so an hour of circles flown over the same track is
  drawn as the track, within one cell of the full path.

Each returns sample indices; the figure draws ``x[idx]``, ``y[idx]`` and says so in its
caption (:func:`describe`). Tables and numbers always use every sample."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "BUCKETS",
    "CELLS",
    "PATH_CELLS",
    "Decimation",
    "cell_indices",
    "describe",
    "minmax_indices",
    "segment_indices",
]

BUCKETS = 1000
"""Time buckets per panel: about one per pixel column of a 7-inch figure shown 150 px/inch."""

CELLS = 300
"""Cells per axis of the grid for dots: about one per pixel of a half-width (3-inch) panel
shown at 100 px/inch, each dot (1.5 pt) about a cell wide."""

PATH_CELLS = 200
"""Cells along the longer side of a top view's path: about one per pixel of its panel (the
axes about 2 inches on their longer side, shown at a browser's 96 px/inch). An hour of
figure-eights: 20,000 segments, a 550 kB SVG (300 cells: 49,000, 1.3 MB)."""

Index = NDArray[np.intp]


@dataclasses.dataclass(frozen=True)
class Decimation:
    """What one figure's decimation did: its kind (``minmax``, ``cells`` or ``segments``), the
    samples per curve, the points drawn (the largest over the figure's curves) and the
    bucket or cell count."""

    kind: str
    samples: int
    drawn: int
    buckets: int


def _bucket_starts(x: NDArray[np.floating], buckets: int) -> Index:
    """Start index of each non-empty bucket of equal width over ``[x[0], x[-1]]`` (x sorted)."""
    x0, x1 = float(x[0]), float(x[-1])
    if not x1 > x0:
        return np.zeros(1, dtype=np.intp)
    b = np.floor((x - x0) * (buckets / (x1 - x0))).astype(np.intp)
    np.minimum(b, buckets - 1, out=b)
    return np.concatenate(([0], np.flatnonzero(np.diff(b)) + 1)).astype(np.intp)


def _first_where(hit: NDArray[np.bool_], seg: Index) -> Index:
    """The first index in each segment where ``hit`` holds (segments without one: none)."""
    idx = np.flatnonzero(hit)
    if idx.size == 0:
        return idx.astype(np.intp)
    s = seg[idx]
    return idx[np.concatenate(([True], s[1:] != s[:-1]))].astype(np.intp)


def minmax_indices(
    x: NDArray[np.floating],
    ys: Sequence[NDArray[np.floating]],
    buckets: int = BUCKETS,
) -> Index:
    """Sorted indices of the samples that draw the curves ``ys`` over the sorted ``x``
    (non-decreasing, finite) exactly at ``buckets`` pixel columns: per bucket of equal width
    in x, the first and last sample and, of every curve, the first sample at its minimum, the
    first at its maximum and the first NaN. All samples when that would not be fewer."""
    n = int(x.shape[0])
    if n <= 4 * buckets or buckets < 1:
        return np.arange(n, dtype=np.intp)
    starts = _bucket_starts(x, buckets)
    counts = np.diff(np.append(starts, n))
    seg = np.repeat(np.arange(starts.size, dtype=np.intp), counts)
    keep = [starts, np.append(starts[1:] - 1, n - 1)]
    for y in ys:
        y = np.asarray(y)
        lo = np.fmin.reduceat(y, starts)
        hi = np.fmax.reduceat(y, starts)
        keep.append(_first_where(y == lo[seg], seg))
        keep.append(_first_where(y == hi[seg], seg))
        nan = np.isnan(y)
        if nan.any():
            keep.append(_first_where(nan, seg))
    return np.unique(np.concatenate(keep)).astype(np.intp)


def _span(v: NDArray[np.floating]) -> tuple[float, float]:
    ok = v[np.isfinite(v)]
    return (float(np.min(ok)), float(np.max(ok))) if ok.size else (0.0, 0.0)


def _cells(
    v: NDArray[np.floating], cells: int, width: float | None = None
) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """Cell number along one axis (0..cells-1) over the finite values' range (each cell
    ``width`` wide, by default the range over ``cells``), and which values are finite."""
    ok = np.isfinite(v)
    c = np.zeros(v.shape[0], dtype=np.int64)
    if not ok.any():
        return c, ok
    lo, hi = _span(v)
    width = (hi - lo) / cells if width is None else width
    if width > 0:
        c[ok] = np.minimum(np.floor((v[ok] - lo) / width).astype(np.int64), cells - 1)
    return c, ok


def cell_indices(x: NDArray[np.floating], y: NDArray[np.floating], cells: int = CELLS) -> Index:
    """Sorted indices of one sample (the first) in every occupied cell of a ``cells x cells``
    grid over the finite data's range: the dots that draw the cloud at that resolution (a
    sample with a NaN coordinate draws nothing and is left out). All finite samples when
    there are no more than ``cells`` of them."""
    cx, okx = _cells(x, cells)
    cy, oky = _cells(y, cells)
    ok = okx & oky
    if int(np.count_nonzero(ok)) <= cells:
        return np.flatnonzero(ok).astype(np.intp)
    key = cx * cells + cy
    idx = np.flatnonzero(ok)
    _, first = np.unique(key[idx], return_index=True)
    return np.sort(idx[first]).astype(np.intp)


def segment_indices(
    x: NDArray[np.floating], y: NDArray[np.floating], cells: int = PATH_CELLS
) -> NDArray[np.intp]:
    """``(k, 2)`` sample index pairs: the segments that draw the path ``(x[i], y[i])`` (in
    sample order) on a ``cells x cells`` grid over its range. Consecutive samples in one
    cell are merged into the first of them, and a segment between the same two cells (in
    either direction) is kept once, so each drawn segment lies within one cell of a piece of
    the full path and every cell the path visits is drawn. Segments touching a NaN are left
    out (a gap stays a gap). The cells are square (a top view has equal axes): ``cells``
    along the longer side of the path's extent."""
    n = int(x.shape[0])
    if n < 2:
        return np.zeros((0, 2), dtype=np.intp)
    (x0, x1), (y0, y1) = _span(x), _span(y)
    width = max(x1 - x0, y1 - y0) / cells
    cx, okx = _cells(x, cells, width)
    cy, oky = _cells(y, cells, width)
    ok = okx & oky
    key = np.where(ok, cx * cells + cy, -1)
    # the first sample of each run of samples in one cell (a NaN run breaks the path)
    first = np.flatnonzero(np.concatenate(([True], key[1:] != key[:-1])))
    a, b = first[:-1], first[1:]
    if first[-1] != n - 1 and ok[n - 1]:
        a, b = np.append(a, first[-1]), np.append(b, n - 1)  # the path's last stretch
    both = ok[a] & ok[b]
    a, b = a[both], b[both]
    ka, kb = key[a], key[b]
    pair = np.minimum(ka, kb) * (cells * cells) + np.maximum(ka, kb)
    _, u = np.unique(pair, return_index=True)
    u = np.sort(u)
    return np.stack([a[u], b[u]], axis=1).astype(np.intp)


def describe(decimations: Sequence[Decimation]) -> str | None:
    """The sentence a caption carries for a figure drawn from decimated series (None when
    nothing was decimated)."""
    done = [d for d in decimations if d.drawn < d.samples]
    if not done:
        return None
    parts = []
    for kind in ("minmax", "cells", "segments"):
        of = [d for d in done if d.kind == kind]
        if not of:
            continue
        n = max(d.samples for d in of)
        drawn = max(d.drawn for d in of)
        k = of[0].buckets
        if kind == "minmax":
            parts.append(
                f"each curve of {n:,} samples is drawn from {drawn:,} of them (min/max "
                f"decimation: in each of {k:,} equal time buckets, about one pixel column "
                f"and {n // k:,} samples each, the first, last, lowest and highest sample is "
                "kept, so every peak and trough is drawn; not a stride)"
            )
        elif kind == "cells":
            parts.append(
                f"the dots of {n:,} samples are drawn as {drawn:,} (one per occupied cell of "
                f"a {k} x {k} grid, about a pixel each, so every extreme is drawn)"
            )
        else:
            parts.append(
                f"each path of {n:,} samples is drawn as {drawn:,} segments (one per pair of "
                f"cells it passes through, {k} cells along the longer side, so within about a "
                "pixel of the full path)"
            )
    return "Decimated for drawing: " + "; ".join(parts) + ". Every number uses all samples."
