"""Closed-loop simulator: determinism, the paper's robust orderings, observers in the loop."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from quadlog.core.laws import method_id, run_law
from quadlog.errors import ScenarioError, UnknownMethodError
from quadlog.sim import load_scenario, simulate
from quadlog.sim.study import MethodResult, paper_tests


def test_same_seed_same_flight_other_seed_other_noise() -> None:
    sc = load_scenario("test1")
    a = simulate(sc, "drag_utilization", seed=4, duration=3.0).log
    b = simulate(sc, "drag_utilization", seed=4, duration=3.0).log
    c = simulate(sc, "drag_utilization", seed=5, duration=3.0).log
    assert a.equals(b)
    assert not np.array_equal(a["p_x"], c["p_x"])
    assert len(a) == 300 and a.t[1] - a.t[0] == pytest.approx(0.01)


def test_logged_state_is_the_onboard_estimate_with_truth_beside_it() -> None:
    sc = load_scenario("test2")
    lg = simulate(sc, "baseline", seed=0, duration=5.0).log
    err = lg.p - lg.vec("p_true")
    # mocap noise 1 mm and a 2 Hz complementary filter: centimetre-level, not zero
    rms = float(np.sqrt(np.mean(err**2)))
    assert 1e-4 < rms < 0.05
    # the accelerometer reads specific force: about -g along body z in steady flight
    assert np.mean(lg["acc_z"]) < -9.0
    # thrust within the vehicle's limits (TWR 4)
    assert np.all(lg["thrust"] <= 4.0 * 0.65 * 9.80665 + 1e-9)


def test_replay_kernel_reproduces_simulated_observer_states() -> None:
    """The simulator and run_law share one implementation: same samples, same states."""
    for scen, method in (
        ("test4", "wso"),
        ("test3", "du_do"),
        ("test1", "adaptive"),
        ("test1", "do"),
    ):
        sc = load_scenario(scen)
        lg = simulate(sc, method, seed=1, duration=8.0).log
        prm = sc.law_params(method)
        obs = lg.vec("obs", ("1", "2", "3"))
        f, _, x = run_law(
            method_id(method),
            prm,
            lg.t,
            lg.p,
            lg.v,
            lg.q,
            lg.vec("p_d"),
            lg.vec("v_d"),
            lg.vec("a_d"),
            lg["thrust"],
            obs[0].copy(),
        )
        np.testing.assert_allclose(x, obs, atol=1e-9, rtol=0)
        np.testing.assert_allclose(f, lg.vec("f_des"), atol=1e-9, rtol=0)


def test_wso_estimates_constant_wind_in_hover_and_flags_nothing_else() -> None:
    sc = load_scenario("hover")
    run = simulate(sc, "wso", seed=0)
    s = run.summary()
    est = np.array(s["v_w_hat_mean_last5s"])
    true = np.array([2.0, -1.0, 0.0])
    # observable (horizontal) axes within 5 %
    assert np.linalg.norm(est[:2] - true[:2]) / np.linalg.norm(true[:2]) < 0.05
    # and the WSO cancels the wind: hover error small
    assert run.rmse < 0.02


@pytest.fixture(scope="module")
def study() -> dict[tuple[str, str], MethodResult]:
    return {(r.scenario, r.method): r for r in paper_tests(seeds=(0, 1, 2))}


def test_paper_ordering_drag_utilization_and_compensation_beat_baseline(
    study: dict[tuple[str, str], MethodResult],
) -> None:
    for test in ("test1", "test2"):
        base = study[(test, "baseline")].rmse
        assert study[(test, "drag_utilization")].rmse < 0.7 * base
        assert study[(test, "compensation")].rmse < 0.7 * base


def test_paper_ordering_wso_beats_drag_utilization_in_wind(
    study: dict[tuple[str, str], MethodResult],
) -> None:
    # Test #4 as written (4 m/s through two assumed 0.2 m jets) gives no robust ordering: the
    # circle crosses each jet in about a tenth of a second, so there is little steady wind to
    # estimate. It is the assumed narrow jets, not the observers' time constants: with the same
    # gains a wind that fills the circle gives the paper's ordering (next test and
    # datasets/scenarios/README.md). Test #3 is asserted here.
    assert study[("test3", "wso")].rmse < study[("test3", "drag_utilization")].rmse
    assert study[("test3", "du_do")].rmse < study[("test3", "drag_utilization")].rmse
    assert study[("test3", "wso")].rmse < study[("test3", "du_do")].rmse


def test_test4_in_a_wind_that_fills_the_circle_orders_as_the_paper() -> None:
    """test4-uniform (4 m/s over the whole circle, the broad-jet limit): the paper's Test #4
    ordering wso < du_do < drag_utilization holds on every seed, with the observers' gains and
    time constants unchanged."""
    sc = load_scenario("test4-uniform")
    for seed in (0, 1):
        mu = {m: simulate(sc, m, seed=seed).rmse for m in ("drag_utilization", "du_do", "wso")}
        assert mu["wso"] < mu["du_do"] < mu["drag_utilization"], (seed, mu)


def test_table_beside_paper(
    study: dict[tuple[str, str], MethodResult], capsys: pytest.CaptureFixture[str]
) -> None:
    """Not an assertion on the paper's numbers (see datasets/scenarios/README.md): printed."""
    with capsys.disabled():
        sys.stderr.write("\n test   method            sim RMSE  paper RMSE\n")
        for (test, m), r in study.items():
            paper = f"{r.paper_rmse:.4f}" if r.paper_rmse is not None else "  -   "
            sys.stderr.write(f" {test:6s} {m:17s} {r.rmse:.4f}    {paper}\n")
    assert all(np.isfinite(r.rmse) for r in study.values())


def test_rotor_speed_dependent_drag_changes_the_flight() -> None:
    a = simulate(load_scenario("excitation"), "drag_utilization", seed=0, duration=6.0).log
    b = simulate(
        load_scenario("excitation-rotordrag"), "drag_utilization", seed=0, duration=6.0
    ).log
    assert b.meta.extra["drag_rotor_speed_dependent"] is True
    assert not np.allclose(a["acc_x"], b["acc_x"])


def test_bad_method_and_duration() -> None:
    sc = load_scenario("test1")
    with pytest.raises(UnknownMethodError, match="unknown method 'pid'"):
        simulate(sc, "pid")
    with pytest.raises(ScenarioError, match="--duration"):
        simulate(sc, "baseline", duration=-1.0)
    with pytest.raises(ScenarioError, match="unknown scenario"):
        load_scenario("test9")


def test_bad_scenario_values_name_the_key(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(
        'vehicle = "5inch"\n[trajectory]\nkind = "circle"\nradius = -1.0\n'
        "speed = 2.0\nheight = 1.0\n"
    )
    with pytest.raises(ScenarioError, match=r"trajectory\.radius' must be positive"):
        load_scenario(str(p))
    p.write_text(
        'vehicle = "5inch"\nmethods = ["wso", "lqr"]\n[trajectory]\nkind = "hover"\n'
        "position = [0, 0, -1]\n"
    )
    with pytest.raises(ScenarioError, match="unknown method 'lqr'"):
        load_scenario(str(p))
    p.write_text(
        'vehicle = "5inch"\n[trajectory]\nkind = "hover"\nposition = [0, 0, -1]\nradius = 2\n'
    )
    with pytest.raises(ScenarioError, match="unknown key"):
        load_scenario(str(p))


def test_faessler_flies_as_the_baseline_when_d_is_zero_and_cancels_drag_otherwise() -> None:
    sc = load_scenario("test1")
    no_drag = dataclasses.replace(sc, vehicle=dataclasses.replace(sc.vehicle, drag_d=np.zeros(3)))
    a = simulate(no_drag, "baseline", seed=2, duration=2.0).log
    b = simulate(no_drag, "faessler", seed=2, duration=2.0).log
    for col in ("p_true_x", "p_true_y", "p_true_z", "thrust", "f_des_x", "f_des_y"):
        assert np.array_equal(a[col], b[col]), col
    # with drag: the reference-based feed-forward cancels most of it (robustly, not a number)
    base = simulate(sc, "baseline", seed=2, duration=14.0)
    fa = simulate(sc, "faessler", seed=2, duration=14.0)
    assert not fa.diverged and fa.rmse < 0.5 * base.rmse


@pytest.mark.parametrize("kind", ["vehicle", "scenario"])
def test_a_name_longer_than_the_system_allows_is_unknown_not_an_internal_error(
    kind: str,
) -> None:
    """The harness (seed 27004): a scenario naming a 300-character vehicle made Path.is_file
    raise ENAMETOOLONG, an internal error."""
    from quadlog.sim.scenario import find_scenario, load_vehicle

    name = "x" * 300
    with pytest.raises(ScenarioError, match=f"unknown {kind}"):
        load_vehicle(name) if kind == "vehicle" else find_scenario(name)
