"""The what-if's re-flight judged by band (:func:`quadlog.replay.whatif.judge_reflight`) and its
ranking's paired intervals (:func:`quadlog.core.intervals.paired_gap`), on error series and
runs made here: a re-flight whose total RMSE agrees but whose error sits in other bands is
refused; one that matches band by band passes; a gap covered by the seeds' scatter is "not
distinguishable", as ``quadlog rmse`` says it."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from quadlog.core.intervals import paired_gap
from quadlog.core.signal import band_rms
from quadlog.replay.whatif import (
    BAND_SHARE,
    ERROR_BANDS_HZ,
    SPECTRUM_RATE,
    BandError,
    judge_reflight,
)

T = np.arange(0.0, 120.0, 0.01)


def _error(slow: float, lap: float, seed: int) -> NDArray[np.float64]:
    """A 3-D tracking error: ``slow`` m RMS at 0.03 Hz (the 0-0.1 Hz band), ``lap`` m RMS at
    0.35 Hz (the 0.1-1 Hz band), and 5 mm of white noise."""
    rng = np.random.default_rng(seed)
    e = np.zeros((T.size, 3))
    e[:, 0] = slow * np.sqrt(2) * np.sin(2 * np.pi * 0.03 * T + 0.4)
    e[:, 1] = lap * np.sqrt(2) * np.sin(2 * np.pi * 0.35 * T + 1.1)
    return e + 0.005 * rng.standard_normal(e.shape)


def _spectrum(logged: NDArray[np.float64], flown: NDArray[np.float64]) -> list[BandError]:
    lo = band_rms(T, logged, ERROR_BANDS_HZ, SPECTRUM_RATE)
    pr = band_rms(T, flown, ERROR_BANDS_HZ, SPECTRUM_RATE)
    return [BandError(b, a, p) for b, a, p in zip(ERROR_BANDS_HZ, lo, pr, strict=True)]


def _rmse(e: NDArray[np.float64]) -> float:
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def test_a_right_total_from_wrong_bands_is_refused() -> None:
    logged = _error(0.02, 0.06, 0)  # most of the error in the lap band
    moved = _error(0.06, 0.02, 1)  # the same energy, moved to the slow band
    assert _rmse(moved) == pytest.approx(_rmse(logged), rel=0.02)  # the total agrees
    spec = _spectrum(logged, moved)
    ratios = [b.ratio for b in spec[:2]]
    assert ratios[0] == pytest.approx(3.0, rel=0.15) and ratios[1] == pytest.approx(1 / 3, rel=0.15)
    ok, reason, judged = judge_reflight(_rmse(logged), _rmse(moved), spec, 0.3)
    assert ok is False and reason is not None
    assert "but not its error by band" in reason and "0.1-1 Hz" in reason
    # the judged bands are those with at least 20 % of the logged energy: the slow band has
    # 0.02^2 / (0.02^2 + 0.06^2) = 10 %, so only the lap band is judged
    assert judged == [(0.1, 1.0)]
    energy = [b.logged_rms_m**2 for b in spec if b.logged_rms_m is not None]
    assert energy[0] / sum(energy) < BAND_SHARE < energy[1] / sum(energy)


def test_a_reflight_that_matches_band_by_band_passes() -> None:
    logged = _error(0.02, 0.06, 0)
    flown = _error(0.021, 0.057, 2)
    ok, reason, _ = judge_reflight(_rmse(logged), _rmse(flown), _spectrum(logged, flown), 0.3)
    assert ok is True and reason is None
    # the total alone out of tolerance is refused as before
    bad, why, _ = judge_reflight(_rmse(logged), 2.0 * _rmse(flown), _spectrum(logged, flown), 0.3)
    assert bad is False and why is not None and "tolerance 30 %" in why


def test_paired_gap_is_distinguishable_only_where_the_seeds_agree() -> None:
    seeds = range(8)
    base = {s: 0.10 + 0.01 * s for s in seeds}
    # every seed 10 % worse: distinguishable (8 seeds, the bootstrap interval excludes zero)
    worse = {s: 1.10 * v for s, v in base.items()}
    g = paired_gap(worse, base)
    assert g.paired and g.seeds == 8
    assert g.gap_percent == pytest.approx(10.0)
    assert g.ci95_percent is not None and g.ci95_percent[0] == pytest.approx(10.0)
    assert g.distinguishable is True and g.paired_t_ci95_percent is None
    # +-10 % by seed in turn: the interval covers zero, not distinguishable
    mixed = {s: v * (1.1 if s % 2 else 0.9) for s, v in base.items()}
    g = paired_gap(mixed, base)
    assert g.ci95_percent is not None and g.ci95_percent[0] < 0 < g.ci95_percent[1]
    assert g.distinguishable is False
    # three seeds (the what-if's default), consistently 2-4 % worse: the bootstrap excludes
    # zero, and below six seeds the paired t-interval must too; it does here
    three = {0: 0.10, 1: 0.12, 2: 0.11}
    g = paired_gap({0: 0.102, 1: 0.1248, 2: 0.1133}, three)
    assert g.paired_t_ci95_percent is not None and g.distinguishable is True
    # one seed much worse, two equal: the resamples of the median touch zero, no claim
    g = paired_gap({0: 0.10, 1: 0.12, 2: 0.15}, three)
    assert g.gap_percent > 0 and g.ci95_percent is not None and g.ci95_percent[0] <= 0
    assert g.distinguishable is False
