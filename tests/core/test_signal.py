"""core.signal and core.rotations.slerp: a source sampled on the time base is copied, not
searched, and the copy is exactly what the general evaluation gives at the knots."""

from __future__ import annotations

import numpy as np
import pytest

from quadlog.core.rotations import _slerp_block, slerp
from quadlog.core.signal import BLOCK, gap_mask, interp_linear, same_times


def _times(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(1e-3, 2e-2, n))
    if n > 10:
        t[n // 2 :] += 1.0  # a gap of a second in the middle
    return t


@pytest.mark.parametrize("n", [2, 3, 257, BLOCK + 5])
def test_on_the_knots_the_shortcut_is_the_general_evaluation(n: int) -> None:
    t = _times(n, n)
    rng = np.random.default_rng(n + 1)
    q = rng.normal(size=(n, 4))
    q[0] = [-0.0, 1e-300, 0.0, -1.0]  # w <= 0: the result has w >= 0
    qs = q / np.linalg.norm(q, axis=1, keepdims=True)
    general = np.concatenate(
        [_slerp_block(t, qs, t[s : s + 1000].copy()) for s in range(0, n, 1000)]
    )
    for on in (t, t.copy()):  # the base itself, or a copy equal in value
        assert same_times(t, on)
        fast = slerp(t, q, on)
        assert np.array_equal(fast, general)  # exactly (the sign of a zero may differ)
        assert np.all(fast[:, 0] >= 0.0)
        y = rng.normal(size=(n, 3))
        assert (
            interp_linear(t, y, on).tobytes()
            == np.stack([np.interp(t, t, y[:, j]) for j in range(3)], axis=1).tobytes()
        )
        mask, thr = gap_mask(t, on, None)
        ref_mask, ref_thr = gap_mask(t, on[:-1], None)  # not the same times: the general path
        assert thr == ref_thr
        assert mask.all() and ref_mask.all()  # every knot is a source stamp, never in a gap


def test_other_times_are_interpolated() -> None:
    t = _times(50, 1)
    mid = 0.5 * (t[:-1] + t[1:])
    assert not same_times(t, mid)
    y = np.arange(50.0)
    assert np.allclose(interp_linear(t, y, mid), np.arange(49) + 0.5)
    mask, thr = gap_mask(t, mid, None)
    assert not mask[24] and mask[:24].all() and mask[25:].all()  # the gap is masked
    assert thr == pytest.approx(max(5.0 * float(np.median(np.diff(t))), 0.05))
