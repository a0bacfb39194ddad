"""Static optimization: affine muscle terms, optimality (KKT), exact-solver agreement."""

import numpy as np
import pytest
import quadprog

from biomech_pipeline.model import ModelError
from biomech_pipeline.model_builder import REFERENCE_POSE_ARM
from biomech_pipeline.model_data import RECORDED_MUSCLES
from biomech_pipeline.static_optimization import (
    STATUS_SOLVED,
    OptimizationError,
    SoSettings,
    StaticOptimization,
    muscle_terms,
)

INFORMED = tuple(RECORDED_MUSCLES.values())


def random_state(rng):
    q = np.array(REFERENCE_POSE_ARM) + rng.normal(0, 0.2, 10)
    return q, rng.normal(0, 1.0, 10)


def torques_from_activations(model, q, qdot, activation):
    terms = muscle_terms(model, q, qdot)
    return terms.a_matrix @ activation + terms.c_vector


def kkt_violation(qp, x):
    """Largest violation of the box-QP optimality conditions (projected gradient)."""
    gradient = qp.hessian @ x + qp.gradient
    scale = np.abs(qp.hessian).max()
    at_lower = x <= qp.lower + 1e-9
    at_upper = x >= qp.upper - 1e-9
    free = ~(at_lower | at_upper)
    violations = np.concatenate(
        [
            np.abs(gradient[free]),
            np.maximum(-gradient[at_lower], 0),
            np.maximum(gradient[at_upper], 0),
        ]
    )
    return violations.max() / scale


def test_muscle_forces_are_affine_in_activation(right_model):
    rng = np.random.default_rng(0)
    q, qdot = random_state(rng)
    terms = muscle_terms(right_model, q, qdot)
    activation = rng.uniform(0, 1, right_model.n_muscles)
    m = right_model.biorbd
    m.updateMuscles(q, qdot, True)
    states = m.stateSet()
    for state, a in zip(states, activation, strict=True):
        state.setActivation(a)
    forces = m.muscleForces(states).to_array()
    np.testing.assert_allclose(forces, terms.gain_n * activation + terms.passive_n, rtol=1e-10)
    torque = m.muscularJointTorque(states, q, qdot).to_array()
    np.testing.assert_allclose(torque, terms.a_matrix @ activation + terms.c_vector, atol=1e-9)


@pytest.mark.parametrize("seed", range(6))
def test_solution_is_optimal_and_matches_quadprog(right_model, seed):
    rng = np.random.default_rng(seed)
    q, qdot = random_state(rng)
    tau = rng.normal(0, 4, 10)
    emg = rng.uniform(0, 0.6, len(INFORMED))
    so = StaticOptimization(right_model, INFORMED)
    result = so.solve(q, qdot, tau, emg)
    assert result.status == STATUS_SOLVED
    qp = so.problem(muscle_terms(right_model, q, qdot), tau, emg)
    x = np.concatenate([result.activation, result.residual])
    assert kkt_violation(qp, x) < 1e-9
    # exact reference: quadprog (Goldfarb-Idnani), bounds as C^T x >= b
    n = x.size
    constraints = np.hstack([np.eye(n), -np.eye(n)])
    bounds = np.concatenate([qp.lower, -qp.upper])
    reference = quadprog.solve_qp(qp.hessian, -qp.gradient, constraints, bounds, 0)[0]
    np.testing.assert_allclose(result.activation, reference[: right_model.n_muscles], atol=1e-4)
    np.testing.assert_allclose(result.residual, reference[right_model.n_muscles :], atol=1e-4)


def test_a_warm_started_stream_stays_exact(right_model):
    """One optimizer over 40 frames of a moving arm (its daqp workspace updated and warm
    started frame to frame): every frame is the exact optimum of its own QP."""
    rng = np.random.default_rng(11)
    so = StaticOptimization(right_model, INFORMED)
    q0, _ = random_state(rng)
    for k in range(40):
        phase = 2 * np.pi * k / 40
        q = q0 + 0.3 * np.sin(phase + np.arange(10))
        qdot = 0.3 * 2 * np.pi * np.cos(phase + np.arange(10))
        tau = 6 * np.sin(phase + np.arange(10) * 0.5)
        emg = 0.3 + 0.2 * np.sin(phase + np.arange(len(INFORMED)))
        result = so.solve(q, qdot, tau, emg)
        qp = so.problem(muscle_terms(right_model, q, qdot), tau, emg)
        assert result.status == STATUS_SOLVED
        assert kkt_violation(qp, np.concatenate([result.activation, result.residual])) < 1e-9


@pytest.mark.parametrize("solver", ["daqp", "osqp"])
def test_bounds_always_hold(right_model, solver):
    rng = np.random.default_rng(7)
    so = StaticOptimization(right_model, INFORMED, SoSettings(solver=solver))
    for _ in range(10):
        q, qdot = random_state(rng)
        result = so.solve(q, qdot, rng.normal(0, 60, 10), rng.uniform(-0.5, 1.5, 8))
        assert (result.activation >= 0).all() and (result.activation <= 1).all()
        assert (np.abs(result.residual) <= 5.0 + 1e-12).all()
        assert (result.force_n >= -1e-9).all()


def test_producible_torques_need_no_residual(right_model):
    rng = np.random.default_rng(3)
    q, qdot = random_state(rng)
    truth = rng.uniform(0.05, 0.3, right_model.n_muscles)
    tau = torques_from_activations(right_model, q, qdot, truth)
    emg = truth[[right_model.names.muscles.index(n) for n in INFORMED]]
    result = StaticOptimization(right_model, INFORMED).solve(q, qdot, tau, emg)
    np.testing.assert_allclose(result.muscle_torque + result.residual, tau, atol=0.02)
    assert np.abs(result.residual).max() < 0.02
    informed = result.activation[[right_model.names.muscles.index(n) for n in INFORMED]]
    np.testing.assert_allclose(informed, emg, atol=0.05)  # EMG tracking dominates its weight


def test_osqp_reaches_the_exact_cost(right_model):
    rng = np.random.default_rng(4)
    exact = StaticOptimization(right_model, INFORMED)
    admm = StaticOptimization(right_model, INFORMED, SoSettings(solver="osqp"))
    for _ in range(5):
        q, qdot = random_state(rng)
        tau, emg = rng.normal(0, 4, 10), rng.uniform(0, 0.6, 8)
        a, b = exact.solve(q, qdot, tau, emg), admm.solve(q, qdot, tau, emg)
        assert b.cost == pytest.approx(a.cost, rel=1e-4, abs=1e-4)


def test_nan_emg_channel_is_tracked_to_zero_not_garbage(right_model):
    q, qdot = random_state(np.random.default_rng(5))
    emg = np.full(8, 0.2)
    emg[2] = np.nan
    result = StaticOptimization(right_model, INFORMED).solve(q, qdot, np.zeros(10), emg)
    assert np.isfinite(result.activation).all()


def test_bad_inputs(right_model):
    with pytest.raises(ModelError, match=r"EMG-informed muscles \['BICEPS'\]"):
        StaticOptimization(right_model, ("BICEPS",))
    so = StaticOptimization(right_model, INFORMED)
    q, qdot = random_state(np.random.default_rng(6))
    with pytest.raises(OptimizationError, match=r"expected \(8,\)"):
        so.solve(q, qdot, np.zeros(10), np.zeros(3))
    with pytest.raises(OptimizationError, match="must all be positive"):
        SoSettings(w_torque=0)
    with pytest.raises(OptimizationError, match="expected 'daqp' or 'osqp'"):
        SoSettings(solver="acados")
