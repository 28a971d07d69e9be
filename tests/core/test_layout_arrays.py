"""The kernels' parameter arrays are filled by name from one layout and read through the named
indices taken from it."""

from __future__ import annotations

import numpy as np
import pytest

from quadlog.core import laws
from quadlog.core.layout import entries, pack
from quadlog.sim import engine, load_scenario
from quadlog.sim.simulate import sensor_array, vehicle_array


def test_pack_fills_by_name_and_refuses_a_mismatch() -> None:
    assert pack(("b", "a"), {"a": 1.0, "b": 2.0}).tolist() == [2.0, 1.0]
    with pytest.raises(ValueError, match=r"missing \['b'\], unknown \['c'\]"):
        pack(("a", "b"), {"a": 1.0, "c": 2.0})
    with pytest.raises(ValueError, match="2 names for 3 values"):
        entries(("x", "y"), [1.0, 2.0, 3.0])


def test_law_params_put_each_gain_where_the_laws_read_it() -> None:
    gains = {
        g: np.array([1.0, 2.0, 3.0]) * (k + 1)
        for k, g in enumerate(("kp", "kd", "d", "gamma", "l_do", "l_wso"))
    }
    prm = laws.law_params(0.9, **gains)
    assert prm.shape == (laws.N_PARAMS,) and prm[laws.P_MASS] == 0.9
    for g, at in (
        ("kp", laws.P_KP),
        ("kd", laws.P_KD),
        ("d", laws.P_D),
        ("gamma", laws.P_GAMMA),
        ("l_do", laws.P_L_DO),
        ("l_wso", laws.P_L_WSO),
    ):
        assert prm[at : at + 3].tolist() == gains[g].tolist(), g
        assert laws.PARAM_LAYOUT[at : at + 3] == tuple(f"{g}_{a}" for a in "xyz")


def test_the_simulators_arrays_hold_the_scenario_by_name() -> None:
    sc = load_scenario("test4")
    v = sc.vehicle
    veh = vehicle_array(v)
    assert veh.shape == (len(engine.VEH_LAYOUT),)
    assert veh[engine.VEH_MASS] == v.mass and veh[engine.VEH_K_F] == v.k_f
    assert veh[engine.VEH_J : engine.VEH_J + 3].tolist() == list(v.inertia)
    assert veh[engine.VEH_D : engine.VEH_D + 3].tolist() == v.drag_d.tolist()
    assert veh[engine.VEH_W_HOVER] == v.hover_speed
    sens = sensor_array(sc, seed=3)
    assert sens.shape == (len(engine.SENS_LAYOUT),)
    assert sens[engine.SENS_POS_NOISE] == sc.sensors.pos_noise
    assert sens[engine.SENS_ACC_BIAS] == sc.sensors.acc_bias
    lim = sc.limits.as_array()
    assert lim[engine.LIM_POSITION_ERROR] == sc.limits.position_error
    assert lim[engine.LIM_TILT] == pytest.approx(np.radians(sc.limits.tilt))


def test_the_drag_fusion_arrays_hold_each_setting_where_the_kernels_read_it() -> None:
    model = laws.drag_model(laws.DRAG_PER_AXIS, 0.15, 0.02, 0.04, (True, False, True), 0.81)
    assert model.shape == (laws.DRAG_MODEL_LEN,)
    assert model[laws.DM_KIND] == laws.DRAG_PER_AXIS and model[laws.DM_MCOEF] == 0.15
    assert model[laws.DM_K_X] == 0.02 and model[laws.DM_K_Y] == 0.04
    assert [model[laws.DM_USE_M], model[laws.DM_USE_BX], model[laws.DM_USE_BY]] == [1, 0, 1]
    assert model[laws.DM_DENSITY] == 0.81
    filt = laws.drag_filter(0.25, 1e-3, 5.0, stop_on_reject=True)
    assert filt.tolist() == [0.25, 1e-3, 5.0, 1.0]
    assert [laws.DF_R_ACC, laws.DF_Q_RATE, laws.DF_GATE, laws.DF_STOP] == [0, 1, 2, 3]
    # the kernel reads them by name: a bluff-body term on one axis only, k = 0.02 m^2/kg, at
    # EAS2TAS 1 (rho 1.225): -0.5 k rho u |u| = -1.225 m/s^2 at 10 m/s on that axis, 0 on the other
    u = np.array([[10.0, 0.0, 0.0], [0.0, 10.0, 0.0]])
    only_x = laws.drag_model(laws.DRAG_PER_AXIS, 0.0, 0.02, 0.5, (False, True, False), 1.0)
    only_y = laws.drag_model(laws.DRAG_PER_AXIS, 0.0, 0.5, 0.02, (False, False, True), 1.0)
    assert laws.drag_specific_force(only_x, u).tolist() == [[-1.225, 0.0], [0.0, 0.0]]
    assert laws.drag_specific_force(only_y, u).tolist() == [[0.0, 0.0], [0.0, -1.225]]
