"""core.signal (its slerp too): a source sampled on the time base is copied, not
searched, and the copy is exactly what the general evaluation gives at the knots."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from quadlog.core.signal import BLOCK, _slerp_block, gap_mask, interp_linear, same_times, slerp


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


def test_derived_specific_force_is_the_filtered_acceleration_rotated_into_the_body() -> None:
    """``derive_specific_force`` on sinusoidal velocities: inside the log, the central
    difference scales a sinusoid of frequency w by ``sin(w dt) / (w dt)`` and the centred
    boxcar of k samples by ``sin(k w dt / 2) / (k sin(w dt / 2))``, both real (no lag), so the
    derived specific force is ``R^T (H a - g e3)`` exactly; the largest deviation from the true
    specific force is the sum of ``|1 - H(w)| a_amp`` over the sinusoids."""
    from quadlog.conventions import G
    from quadlog.core.rotations import quat_to_rot
    from quadlog.core.signal import derive_specific_force

    dt, window = 0.02, 0.1  # 50 Hz motion capture, k = 5
    k = 5
    t: NDArray[np.float64] = np.arange(1000, dtype=np.float64) * dt
    comps = [(0, 1.8, 0.8), (1, 1.2, 1.6), (2, 0.4, 0.8), (0, 0.3, 5.0)]  # axis, amp, w
    v = np.zeros((t.size, 3))
    a = np.zeros((t.size, 3))
    a_filt = np.zeros((t.size, 3))
    bound = 0.0
    for axis, amp, w in comps:
        v[:, axis] += amp * np.sin(w * t)
        a[:, axis] += amp * w * np.cos(w * t)
        h = np.sin(w * dt) / (w * dt) * np.sin(k * w * dt / 2) / (k * np.sin(w * dt / 2))
        a_filt[:, axis] += h * amp * w * np.cos(w * t)
        bound += abs(1.0 - h) * amp * w
    yaw, roll = 0.7 * np.sin(0.3 * t), 0.2 * np.sin(0.9 * t)
    q = np.stack(
        [
            np.cos(yaw / 2) * np.cos(roll / 2),
            np.cos(yaw / 2) * np.sin(roll / 2),
            np.sin(yaw / 2) * np.sin(roll / 2),
            np.sin(yaw / 2) * np.cos(roll / 2),
        ],
        axis=1,
    )
    r = quat_to_rot(q)
    grav = np.array([0.0, 0.0, G])
    f = derive_specific_force(t, v, q, window)
    inner = slice(k, t.size - k)  # the ends: one-sided differences and padding
    f_filt = np.einsum("nji,nj->ni", r, a_filt - grav)
    np.testing.assert_allclose(f[inner], f_filt[inner], rtol=0, atol=1e-9)
    f_true = np.einsum("nji,nj->ni", r, a - grav)
    err = np.linalg.norm(f[inner] - f_true[inner], axis=1)
    assert float(np.max(err)) <= bound + 1e-9


def test_band_rms_finds_a_sinusoid_and_an_offset_in_their_bands() -> None:
    """Parseval on a known signal: an offset c lies wholly in the lowest band (RMS c), a sine of
    amplitude a at 0.35 Hz in the band holding 0.35 Hz (RMS a / sqrt 2), a second one at 3 Hz
    in its own; the squares of the bands add up to the mean square of the signal."""
    from quadlog.core.signal import band_rms

    t = np.arange(0.0, 60.0, 0.01)
    c, a1, a2 = 0.02, 0.05, 0.01
    e = np.stack(
        [c + a1 * np.sin(2 * np.pi * 0.35 * t), a2 * np.sin(2 * np.pi * 3.0 * t), 0 * t], axis=1
    )
    bands = [(0.0, 0.1), (0.1, 1.0), (1.0, 5.0), (5.0, 50.0)]
    got = band_rms(t, e, bands)
    assert got[0] == pytest.approx(c, rel=0.03)
    assert got[1] == pytest.approx(a1 / np.sqrt(2), rel=0.03)
    assert got[2] == pytest.approx(a2 / np.sqrt(2), rel=0.03)
    assert got[3] is not None and got[3] < 1e-4
    ms = float(np.mean(np.sum(e * e, axis=1)))
    assert sum(x * x for x in got if x is not None) == pytest.approx(ms, rel=0.02)
    # a 20 Hz log has nothing to say above its 10 Hz Nyquist frequency
    slow = band_rms(t[::5], e[::5], bands)
    assert slow[3] is None and slow[1] == pytest.approx(a1 / np.sqrt(2), rel=0.03)
