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


def test_dofs_left_to_the_prediction_are_not_updated_and_the_rest_are(right_model):
    """The Schmidt-Kalman "consider" update, computed here densely from the documented
    model (constant acceleration, white-jerk process noise, H = [J 0 0], r I): the gain's
    rows of the unobserved DoFs (q, qdot, qddot) zero, the others the full filter's, the
    covariance by the Joseph form; the unobserved DoFs equal the prediction."""
    n, period, r = right_model.nq, 1.0 / RATE_HZ, 1e-8
    rng = np.random.default_rng(4)
    start = np.array(REFERENCE_POSE_ARM)
    ekf = MarkerEkf(right_model, RATE_HZ, r, 1e-5, start)
    for i in range(5):  # a covariance with correlations
        pose = start + 0.01 * i
        ekf.update(right_model.technical_markers(pose) + rng.normal(0, 0.002, (13, 3)))
    x, p = np.concatenate([ekf.q, ekf.qdot, ekf.qddot]), ekf._covariance.copy()
    eye = np.eye(n)
    f = np.block(
        [
            [eye, period * eye, 0.5 * period**2 * eye],
            [0 * eye, eye, period * eye],
            [0 * eye, 0 * eye, eye],
        ]
    )
    jerk = [[period**5 / 20, period**4 / 8, period**3 / 6]]
    jerk += [[period**4 / 8, period**3 / 3, period**2 / 2], [period**3 / 6, period**2 / 2, period]]
    x, p = f @ x, f @ p @ f.T + np.kron(np.array(jerk), eye)
    markers = right_model.technical_markers(start + 0.06)
    markers[[10, 12]] = np.nan
    seen = ~np.isnan(markers[:, 0])
    jacobian = right_model.technical_markers_jacobian(x[:n])[seen].reshape(-1, n)
    h = np.hstack([jacobian, np.zeros((len(jacobian), 2 * n))])
    innovation = (markers[seen] - right_model.technical_markers(x[:n])[seen]).reshape(-1)
    gain = p @ h.T @ np.linalg.inv(h @ p @ h.T + r * np.eye(len(innovation)))
    unobserved = np.zeros(n, dtype=bool)
    unobserved[[7, 9]] = True  # humeral rotation, pronation
    gain[np.tile(unobserved, 3)] = 0.0
    expected = x + gain @ innovation
    keep = np.eye(3 * n) - gain @ h
    expected_p = keep @ p @ keep.T + r * gain @ gain.T
    ekf.update(markers, unobserved)
    state = np.concatenate([ekf.q, ekf.qdot, ekf.qddot])
    assert np.allclose(state, expected, atol=1e-9, rtol=0)
    assert np.allclose(ekf._covariance, expected_p, atol=1e-12, rtol=1e-6)
    assert (state[np.tile(unobserved, 3)] == x[np.tile(unobserved, 3)]).all()
    assert np.abs(state - x)[np.tile(~unobserved, 3)].max() > 1e-3  # the others moved
