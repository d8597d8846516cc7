"""Sample-by-sample flight equals the batch flight (linear and RotorPy)."""

from __future__ import annotations

import numpy as np
import pytest

from pmol.errors import InputError
from pmol.models import VehicleModel
from pmol.references import Route
from pmol.sim import LinearSimulator, LinearStepper, RotorPySimulator, SimulationError, stepper_for

from conftest import COUPLED, SEED_A

DT = 0.01


def _fly_stepping(stepper, setpoint, start):
    pos = [stepper.reset(start)]
    for sp in setpoint[:-1]:
        pos.append(stepper.step(sp))
    return np.array(pos)


@pytest.mark.parametrize("table", [SEED_A, COUPLED])
def test_linear_stepping_equals_the_batch_flight(table):
    model = VehicleModel.from_table("A", table, DT)
    ref = Route([[1, 2, 3], [2, 2, 3], [2, 3, 4]], "minjerk", 0.6, 0.3).sample(DT)
    rng = np.random.default_rng(3)
    setpoint = ref.positions + 0.05 * rng.normal(size=ref.positions.shape)
    sim = LinearSimulator(model)
    batch = sim.fly(setpoint, ref.start)
    live = _fly_stepping(stepper_for(sim), setpoint, ref.start)
    assert live.shape == batch.shape
    np.testing.assert_allclose(live, batch, rtol=0, atol=1e-12)


def test_stepping_needs_reset_and_finite_setpoints():
    st = LinearStepper(VehicleModel.from_table("A", SEED_A, DT))
    with pytest.raises(InputError, match="reset"):
        st.step([0, 0, 0])
    st.reset([0, 0, 0])
    with pytest.raises(InputError, match="finite"):
        st.step([0, np.nan, 0])


@pytest.mark.rotorpy
def test_rotorpy_stepping_equals_the_batch_flight():
    pytest.importorskip("rotorpy")
    sim = RotorPySimulator(name="cf", dt=0.01, vehicle="crazyflie", wind=(0.5, 0.0, 0.0))
    ref = Route([[0, 0, 1], [0.3, 0, 1.1], [0.3, 0.2, 1.0]], "minjerk", 0.5, 0.2).sample(0.01)
    batch = sim.fly(ref.positions, ref.start)
    live = _fly_stepping(stepper_for(sim), ref.positions, ref.start)
    np.testing.assert_allclose(live, batch, rtol=0, atol=1e-12)


@pytest.mark.rotorpy
def test_rotorpy_stepping_refuses_derivative_feedforward_and_reports_divergence():
    pytest.importorskip("rotorpy")
    with pytest.raises(InputError, match="feedforward"):
        stepper_for(RotorPySimulator(name="cf", dt=0.01, feedforward="derivatives"))
    st = stepper_for(RotorPySimulator(name="cf", dt=0.01))
    st.reset([0, 0, 1])
    with pytest.raises(SimulationError, match="setpoint"):
        for _ in range(50):
            st.step([50.0, 0, 1])
