"""Wind that changes with height (identify --wind): the wind per height band and the fitted
power law on a simulated climb through ArduPilot SITL's square-law gradient, against the
simulator's own wind; no gradient reported in a wind that does not change with height; the
held D's and offsets' uncertainty in each band (an exact identity with the fit's own covariance
of the constant wind) and every band gated as the constant wind is."""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from quadlog.identify import IdentifyOptions, identify
from quadlog.identify.fit import DragData, fit_drag
from quadlog.identify.gradient import BandFit, BandSolver, WindProfile, band_fit, profile_of
from quadlog.identify.plausible import Plausibility
from quadlog.model.flightlog import FlightLog
from quadlog.sim.scenario import load_scenario
from quadlog.sim.simulate import simulate

_FLIGHTS: dict[str, FlightLog] = {}


def _flight(gradient: bool, seed: int = 0) -> FlightLog:
    key = f"{'gradient' if gradient else 'uniform'}{seed}"
    if key not in _FLIGHTS:
        sc = load_scenario("excitation-gradient")  # 3 m .. 29 m, [4, -3] m/s * sqrt(h / 60 m)
        if not gradient:
            sc = dataclasses.replace(sc, wind_base=np.array([2.0, -1.5, 0, 0, 0, 0, 0, 0]))
        _FLIGHTS[key] = simulate(sc, "drag_utilization", seed=seed).log
    return _FLIGHTS[key]


def test_bands_and_power_law_recover_the_square_law() -> None:
    log = _flight(True)
    d = identify([log], IdentifyOptions(wind=True)).to_dict()
    prof = d["wind_by_height"]
    assert prof["changes_with_height"] and prof["p_value"] < 1e-6
    h = -log["p_z"]
    truth = np.hypot(log["wind_x"], log["wind_y"])
    lows = []
    for b in prof["bands"]:
        inside = (h >= b["lo"]) & (h <= b["hi"])
        assert abs(b["speed"] - float(np.mean(truth[inside]))) < 0.1, b
        assert b["wind"][2] is None  # d3 ~ 0: the vertical wind is not determined
        lows.append(b["lo"])
    assert lows == sorted(lows) and prof["bands"][0]["lo"] < 4 and prof["bands"][-1]["hi"] > 28
    pr = prof["profile"]
    assert pr["alpha_ci95"][0] < 0.5 < pr["alpha_ci95"][1]  # SITL's sqrt(h / 60 m)
    at60 = pr["speed_ref"] * (60.0 / pr["h_ref"]) ** pr["alpha"]
    assert abs(at60 - 5.0) < 0.25  # |(4, -3)| m/s at the reference height
    assert any("changes with height" in w for w in d["warnings"])


def test_a_wind_that_does_not_change_with_height_is_said_so() -> None:
    d = identify([_flight(False)], IdentifyOptions(wind=True)).to_dict()
    prof = d["wind_by_height"]
    assert not prof["changes_with_height"], prof["verdict"]
    assert "no change of the wind with height" in prof["verdict"]
    for b in prof["bands"]:
        assert b["ci95"][0][0] - 0.05 < 2.0 < b["ci95"][0][1] + 0.05


def test_a_level_flight_has_no_bands() -> None:
    log = simulate(load_scenario("excitation-wind"), "drag_utilization", seed=0).log
    d = identify([log], IdentifyOptions(wind=True)).to_dict()
    why = d["wind_by_height"]["not_determined"]
    assert "spans only" in why and "need 5 m" in why


def _synthetic(n: int = 3000, seed: int = 1) -> DragData:
    """A flight of known D (0.3, 0.35 1/s), offsets (0.1, -0.05 m/s^2) and wind (3, -2 m/s)
    through the linear model, every heading flown, 0.05 m/s^2 noise."""
    rng = np.random.default_rng(seed)
    t: NDArray[np.float64] = np.arange(n, dtype=np.float64) * 0.02
    yaw = np.linspace(0.0, 4 * np.pi, n)
    r = Rotation.from_euler("zyx", np.c_[yaw, 0.1 * np.sin(t), 0.1 * np.cos(0.7 * t)]).as_matrix()
    v = np.c_[5 * np.sin(0.3 * t), 4 * np.cos(0.23 * t), 0.5 * np.sin(t)]
    u = np.einsum("nji,nj->ni", r, v - np.array([3.0, -2.0, 0.0]))
    acc = -np.array([0.3, 0.35, 0.0]) * u + np.array([0.1, -0.05, 0.0])
    return DragData(t, acc + 0.05 * rng.standard_normal((n, 3)), v, r)


def test_a_band_of_every_sample_is_the_fits_constant_wind_with_its_covariance() -> None:
    """The delta method's identity: with the held D and offsets' covariance carried in, one
    band of all the samples has exactly the joint fit's wind and (iid) covariance of it; the
    band's data alone (what the bands reported before) are materially narrower."""
    d = _synthetic()
    fit = fit_drag([d], (0, 1), bias=True, wind=True)
    i = [fit.names.index(f"wind_{c}[0]") for c in "xy"]
    bf = band_fit(d, np.arange(len(d)), fit, 0, iid=True)
    np.testing.assert_allclose(bf.wind[:2], fit.params[i], atol=1e-9)
    np.testing.assert_allclose(bf.cov[:2, :2], fit.cov_iid[np.ix_(i, i)], rtol=1e-8)
    assert bf.shared is not None
    np.testing.assert_allclose(bf.cov - bf.cov_data, bf.shared @ bf.shared.T, atol=1e-15)
    assert np.all(np.diag(bf.cov_data)[:2] < 0.9 * np.diag(bf.cov)[:2])
    # with the HAC covariances, as reported: the same up to the sandwich's cross terms
    hac = band_fit(d, np.arange(len(d)), fit, 0)
    np.testing.assert_allclose(hac.cov[:2, :2], fit.cov[np.ix_(i, i)], rtol=0.1)


def test_band_intervals_cover_the_simulators_wind() -> None:
    """Each band's 95 % interval of x and y holds the simulator's mean wind over the band's
    samples at the stated rate: 32 intervals (two seeds, the climb through the gradient and
    the uniform wind, 4 bands, x and y) miss at most 4 times (the binomial's 97.7 % quantile
    at 5 %; the data's own intervals alone, without the held D and offsets, missed 6)."""
    misses = []
    for seed in (0, 1):
        for gradient in (True, False):
            log = _flight(gradient, seed)
            prof = identify([log], IdentifyOptions(wind=True)).to_dict()["wind_by_height"]
            h = -log["p_z"]
            for b in prof["bands"]:
                inside = (h >= b["lo"]) & (h <= b["hi"])
                for j, c in enumerate("xy"):
                    truth = float(np.mean(log[f"wind_{c}"][inside]))
                    lo, hi = b["ci95"][j]
                    if not lo < truth < hi:
                        misses.append((seed, gradient, b["h"], c, b["wind"][j] - truth))
                    sd = b["raw"]["std_data_only"][j]
                    assert (hi - lo) / 2 > 1.96 * sd  # the held parameters' part is counted
    assert len(misses) <= 4, misses


def _solver(winds: list[list[float]], sd: float) -> tuple[NDArray[np.float64], BandSolver]:
    h = np.linspace(1.0, 41.0, 800)

    def solve(idx: NDArray[np.intp]) -> BandFit:
        b = min(int(np.median(h[idx]) // 10), len(winds) - 1)
        cov = np.diag([sd**2, sd**2, 0.0])
        return BandFit(np.array(winds[b]), cov, 2, cov)

    return h, solve


def test_a_band_beyond_the_bounds_has_no_wind_and_no_verdict() -> None:
    """A band faster than the physical bound, or with an interval wider than the constant
    wind's gate, is not determined (its figures under raw), and no change with height is
    claimed from it."""
    bounds = Plausibility()
    for winds, sd, word in (
        ([[2.0, 0.0, 0.0], [55.0, 3.0, 0.0], [3.0, 0.0, 0.0], [3.5, 0.0, 0.0]], 0.1, "bound"),
        ([[2.0, 0.0, 0.0], [2.5, 0.0, 0.0], [3.0, 0.0, 0.0], [3.5, 0.0, 0.0]], 3.0, "wider"),
    ):
        h, solve = _solver(winds, sd)
        prof = profile_of(h, solve, 0.0, None, bounds)
        assert isinstance(prof, WindProfile)
        bad = [b for b in prof.bands if b.speed is None]
        assert bad and all(b.wind[0] is None and b.ci95[0] is None for b in bad)
        assert all(word in (b.not_determined[0] or "") for b in bad)
        assert all(b.raw["wind"] is not None for b in bad)
        assert not prof.changes_with_height and prof.p_value is None and prof.alpha is None
        assert "not determined" in prof.verdict
    h, solve = _solver([[2.0, 0.0, 0.0], [2.5, 0.0, 0.0], [3.0, 0.0, 0.0], [3.5, 0.0, 0.0]], 0.1)
    prof = profile_of(h, solve, 0.0, None, bounds)
    assert isinstance(prof, WindProfile) and prof.changes_with_height
