"""The marker EKF against biorbd's own filter, and its projection onto the joint ranges."""

import numpy as np

from biomech_pipeline.marker_ekf import MarkerEkf
from biomech_pipeline.model_builder import REFERENCE_POSE_ARM

RATE_HZ = 60.0


def test_the_filter_follows_markers_as_biorbds_kalman_filter_does(right_model):
    """Noisy markers of a moving arm, one marker missing now and then: started at the
    first frame's pose, the state equals biorbd's KalmanReconsMarkers' frame by frame
    (the same noise model; biorbd's warm-up on its first frame stays where it starts
    when that is the frame's pose)."""
    import biorbd

    rng = np.random.default_rng(3)
    n = right_model.nq
    t = np.arange(90) / RATE_HZ
    poses = REFERENCE_POSE_ARM + 0.3 * np.sin(2 * np.pi * t[:, None] + np.arange(n))
    reference = biorbd.KalmanReconsMarkers(
        right_model.biorbd, biorbd.KalmanParam(RATE_HZ, 1e-8, 1e-5)
    )
    zeros = np.zeros(n)
    reference.setInitState(poses[0], zeros, zeros)
    q = biorbd.GeneralizedCoordinates(right_model.biorbd)
    qdot = biorbd.GeneralizedVelocity(right_model.biorbd)
    qddot = biorbd.GeneralizedAcceleration(right_model.biorbd)
    ekf = MarkerEkf(right_model, RATE_HZ, 1e-8, 1e-5, poses[0])
    worst = 0.0
    for i, pose in enumerate(poses):
        markers = right_model.technical_markers(pose) + rng.normal(0.0, 0.002, (13, 3))
        if i % 5 == 0:
            markers[i % 13] = np.nan
        if i == 0:  # biorbd's warm-up: exact markers of the start pose
            markers = right_model.technical_markers(pose)
        reference.reconstructFrame(right_model.biorbd, markers.reshape(-1), q, qdot, qddot)
        ekf.update(markers)
        worst = max(
            worst, np.abs(ekf.q - q.to_array()).max(), np.abs(ekf.qdot - qdot.to_array()).max() / 10
        )
    assert worst < 1e-6


def test_the_projection_onto_the_ranges_is_weighted_by_the_covariance(right_model):
    """A state past two bounds, the covariance correlated: the projection is the state
    nearest the filter's in its own metric ((x - x0)^T P^-1 (x - x0), found here by SLSQP)
    with those DoFs on their bounds, so correlated DoFs move with them; then rates that
    point out of the box are removed."""
    from scipy.optimize import minimize

    n = right_model.nq
    ekf = MarkerEkf(right_model, RATE_HZ, 1e-8, 1e-5, np.array(REFERENCE_POSE_ARM))
    rng = np.random.default_rng(5)
    root = rng.normal(size=(3 * n, 3 * n))
    covariance = root @ root.T + 0.1 * np.eye(3 * n)
    ekf._covariance = covariance.copy()
    lower, upper = right_model.q_lower, right_model.q_upper
    q = np.clip(np.array(REFERENCE_POSE_ARM), lower + 0.1, upper - 0.1)
    q[0], q[5] = upper[0] + 0.05, lower[5] - 0.05
    ekf.set_state(q, rng.normal(size=n), rng.normal(size=n))
    start = ekf._x.copy()
    active = ekf.constrain(lower, upper)

    metric = np.linalg.inv(covariance)
    bounds = [
        {"type": "eq", "fun": lambda x: x[0] - upper[0]},
        {"type": "eq", "fun": lambda x: x[5] - lower[5]},
    ]
    nearest = minimize(
        lambda x: (x - start) @ metric @ (x - start),
        start,
        jac=lambda x: 2 * metric @ (x - start),
        constraints=bounds,
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 500},
    ).x
    assert ((nearest[:n] >= lower - 1e-9) & (nearest[:n] <= upper + 1e-9)).all()
    expected = nearest.copy()
    for block in (n, 2 * n):
        if expected[block] > 0:  # DoF 0 on its upper bound: no rate outwards
            expected[block] = 0.0
        if expected[block + 5] < 0:  # DoF 5 on its lower bound
            expected[block + 5] = 0.0
    assert list(np.flatnonzero(active)) == [0, 5]
    assert ekf.q[0] == upper[0] and ekf.q[5] == lower[5]
    np.testing.assert_allclose(ekf._x, expected, atol=1e-6)
    assert np.abs(ekf.q - start[:n])[1:5].max() > 1e-3  # correlated DoFs moved too
