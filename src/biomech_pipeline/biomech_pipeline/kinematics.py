"""Inverse kinematics per frame with an extended Kalman filter (`marker_ekf`: biorbd's
filter model, held within the joint ranges).

Markers come in as `(n_markers, 3)` metres in the model's lab frame, in the
model's technical-marker order; NaN marks a missing marker. The first frame
with enough markers is fitted by least squares (scipy, analytic Jacobian)
and seeds the EKF, which then runs one step per camera frame. A jump in frame
numbers (dropped camera frames) advances the EKF by prediction steps, so
velocities and accelerations stay in physical units.

Robustness: before each update, a marker farther than `outlier_m` beyond its own
misfit (the running mean of its distance from the model, what the model cannot fit
of it) from where the EKF's prediction puts it is left out of that update (a
mislabelled marker must not drag the model away). The filter restarts from a
least-squares fit only when it has lost the markers: when the prediction
error (RMS over the measured markers, outliers included) exceeds, by
`restart_m`, the residual the model itself reaches on these markers (a
running mean of the post-update residual), for `restart_frames` frames in a
row. A subject who does not match the model (an unscaled model, a real
body) leaves every frame centimetres from the best fit; an absolute limit
restarted such a filter every few frames. Both are counted (`outliers`,
`restarts`).

Continuity: every least-squares fit (restart, refit after a hold) starts from
the current state and its rotations are unwrapped against it, so the output
never jumps by a turn (a fit lands on any of the equivalent angles); its
number of evaluations is bounded (`fit_max_evaluations`).

Per frame, `JointState.diagnostics` says what happened (`IkDiagnostics`:
residual, outliers, held DoFs, restart, refit);
`MarkerIK.counters()` sums it.

A DoF that the measured markers do not observe is held at its last observed
value with zero velocity and acceleration once that lasts `hold_after_frames`
frames: no marker on its segment or the segments it carries (pronation while
the radial styloid is hidden), or markers that cannot tell it apart from the
other DoFs (its identifiability below `observable_m_per_rad`: the radial
styloid alone, both ulna markers hidden, cannot say how much pronation and how
much elbow flexion it sees), or markers the model misfits that see it far less
well than all markers do (`observable_share`, `misfit_angle_rad`: on the real
trial the misfit of the radial styloid alone turned pronation by 60 deg). The EKF
alone would extrapolate or drift through the whole occlusion (counted:
`held_frames`, DoF-frames). From its first unobserved frame a DoF is left to the
filter's prediction (`MarkerEkf.update`'s consider update: the markers do not
pull it), once held the filter holds it too, and it stays unobserved until a
marker comes back.

Joint ranges: `fit_pose` keeps a pose within the model's ranges (the scale
tool's static pose, and every fit of the IK: its start, restarts and refits),
and the filter's state is projected onto them after every update
(`MarkerEkf.constrain`, weighted by the filter's covariance: the DoFs correlated
with one on its bound take up what the markers ask; its velocity and
acceleration away from the box removed). Counted per frame (`at_bound_dofs`)
and over the run (`at_bound_frames`, DoF-frames). The residual is the output
pose's (with DoFs held, the held values').
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from biomech_pipeline.marker_ekf import MarkerEkf
from biomech_pipeline.model import BiomechModel


class KinematicsError(ValueError):
    """Unusable settings or marker input (shape, units)."""


def fit_pose(
    model: BiomechModel,
    markers_m: np.ndarray,
    start: np.ndarray | None = None,
    max_evaluations: int | None = None,
    prior_rad: dict[str, float] | None = None,
    prior_weight_m_per_rad: float = 0.0,
    robust_m: float | None = None,
    within_ranges: bool = True,
) -> np.ndarray:
    """q minimizing the distance between the model's technical markers and `markers_m`
    (n_technical, 3; NaN ignored), within the model's joint ranges (bounded least squares)
    unless `within_ranges` is False.

    start: where the solver starts (clipped into the ranges); None: every quarter turn of
    the root's rotations is tried (the subject may face any lab direction) and the best
    fit refined (the starts compared in plain squares, then the robust loss applied), its
    rotations without a range returned in (-pi, pi]. prior_rad: DoF name -> value the
    pose is pulled towards, prior_weight_m_per_rad metres of marker residual per radian;
    robust_m: least scale (m)
    of a Cauchy loss, so that a marker far off does not pull the pose (None: plain
    squares); without `start`, the scale is at least the plain fit's median marker
    distance.
    """
    valid = ~np.isnan(markers_m).any(axis=1)
    target = markers_m[valid].reshape(-1)
    prior_rad = prior_rad or {}
    dofs = list(model.names.dofs)
    unknown = sorted(set(prior_rad) - set(dofs))
    if unknown:
        raise KinematicsError(f"prior pose names {unknown}, not DoFs of the model: {dofs}")
    index = np.array([dofs.index(n) for n in prior_rad], dtype=int)
    prior = np.array(list(prior_rad.values()), dtype=float)
    weight = prior_weight_m_per_rad
    regular = np.zeros((index.size, model.nq))
    regular[np.arange(index.size), index] = weight

    def residual(q: np.ndarray) -> np.ndarray:
        fit = model.technical_markers(q)[valid].reshape(-1) - target
        return np.concatenate([fit, weight * (q[index] - prior)]) if index.size else fit

    def jacobian(q: np.ndarray) -> np.ndarray:
        rows = model.technical_markers_jacobian(q)[valid].reshape(-1, model.nq)
        return np.vstack([rows, regular]) if index.size else rows

    lower, upper = model.q_lower, model.q_upper
    if not within_ranges:
        lower, upper = np.full(model.nq, -np.inf), np.full(model.nq, np.inf)
    bounded = bool(np.isfinite(lower).any() or np.isfinite(upper).any())
    options: dict = {"jac": jacobian}
    if robust_m is not None:
        options.update(loss="cauchy", f_scale=robust_m)
    if bounded or robust_m is not None:
        options.update(method="trf", bounds=(lower, upper))
    else:
        options.update(method="lm")
    span = np.where(np.isfinite(upper - lower), upper - lower, 0.0)

    def inside(q: np.ndarray) -> np.ndarray:
        return np.clip(q, lower + 1e-9 * span, upper - 1e-9 * span)

    if start is not None:
        limit = {} if max_evaluations is None else {"max_nfev": max_evaluations}
        return least_squares(residual, inside(np.asarray(start, float)), **options, **limit).x
    base = np.zeros(model.nq)
    base[index] = prior
    root = list(model.root_rotation_dofs())
    starts, seen_poses = [], set()
    for turns in np.ndindex(*(4,) * len(root)):
        q0 = base.copy()
        q0[root] = np.array(turns) * (np.pi / 2)
        q0 = inside(np.where(q0 > np.pi, q0 - 2 * np.pi, q0))
        pose = tuple(np.round(model.technical_markers(q0), 4).ravel())  # 64 turns, 24 poses
        if pose not in seen_poses:
            seen_poses.add(pose)
            starts.append(q0)
    if len(starts) == 1:
        return _within_a_turn(model, least_squares(residual, starts[0], **options).x)
    # the starts compete in plain squares, and the robust loss's scale is at least the
    # median marker distance of the plain fit: a Cauchy loss of a scale below the model's
    # typical misfit prefers fitting a few markers exactly to fitting all of them roughly
    # (measured: on a real static trial, Cauchy 1 cm with every marker ~4 cm off chose a
    # pose that fits the arm and leaves the thorax markers 30 cm off)
    plain = {k: v for k, v in options.items() if k not in ("loss", "f_scale")}
    # the coarse round unbounded (Levenberg-Marquardt, ~10x cheaper than the bounded
    # trust region), its winner refined within the ranges
    coarse = [least_squares(residual, q0, max_nfev=30, jac=jacobian, method="lm") for q0 in starts]
    best = inside(min(coarse, key=lambda fit: fit.cost).x)
    if robust_m is None:
        return _within_a_turn(model, least_squares(residual, best, **options).x)
    best = inside(least_squares(residual, best, **plain).x)
    misfit = np.linalg.norm(model.technical_markers(best)[valid] - markers_m[valid], axis=1)
    options["f_scale"] = max(robust_m, float(np.median(misfit)))
    return _within_a_turn(model, least_squares(residual, best, **options).x)


def _rms_distance(markers_m: np.ndarray, modelled_m: np.ndarray) -> float:
    """RMS distance (m) of the measured markers (NaN: not measured) from the model's."""
    difference = markers_m - modelled_m
    squared = np.einsum("ij,ij->i", difference, difference)
    squared = squared[~np.isnan(squared)]
    return float(np.sqrt(squared.mean())) if squared.size else float("nan")


def _identifiability(jacobian: np.ndarray) -> np.ndarray:
    """Per DoF, 1 / sqrt([(J^T J + e I)^-1]_jj) (m/rad or m/m) of markers whose Jacobian
    is `jacobian` (n_markers, 3, nq); e = (1 mm/rad)^2."""
    rows = jacobian.reshape(-1, jacobian.shape[-1])
    normal = rows.T @ rows + 1e-6 * np.eye(rows.shape[1])
    return 1.0 / np.sqrt(np.diag(np.linalg.inv(normal)))


def _within_a_turn(model: BiomechModel, q: np.ndarray) -> np.ndarray:
    """q with every rotation that has no range brought into (-pi, pi] (the same pose)."""
    free = np.array(["_Rot" in n for n in model.names.dofs]) & ~(
        np.isfinite(model.q_lower) | np.isfinite(model.q_upper)
    )
    turns = np.ceil((q - np.pi) / (2 * np.pi))
    return np.where(free, q - 2 * np.pi * turns, q)


@dataclass(frozen=True)
class IkSettings:
    """EKF settings: rate_hz of the camera; noise_factor: measurement noise variance
    (m^2, biorbd's noise factor); error_factor = initial state variance; min_markers to
    initialize; outlier_m: largest distance (m) of a marker from its predicted position
    beyond its misfit, for at most outlier_frames frames in a row;
    restart_m / restart_frames: excess (m) of the prediction error RMS over the residual
    baseline, and the run length of such frames, that restart the EKF;
    baseline_frames: frames of the running mean of the post-update residual (the baseline);
    fit_max_evaluations: residual evaluations of a restart's or refit's least squares;
    hold_after_frames: frames without an observing marker before a DoF is held;
    observable_m_per_rad: least identifiability (m/rad, or m/m) of an observed DoF;
    observable_share, misfit_angle_rad: a DoF the seen markers identify less than
    observable_share as well as all markers do is unobserved where their median misfit
    (m) exceeds misfit_angle_rad (rad) times its identifiability.

    noise_factor 1e-8 gave the lowest angle error on 60 RPM motion with 2 mm
    marker noise (mean RMSE 1.2 deg vs 1.4 at 1e-10, 2.0 at 1e-7, 4.7 at 1e-6):
    larger values make the filter lag behind fast arm motion.
    """

    rate_hz: float = 60.0
    noise_factor: float = 1e-8
    error_factor: float = 1e-5
    min_markers: int = 6
    outlier_m: float = 0.05
    outlier_frames: int = 3
    restart_m: float = 0.02
    restart_frames: int = 5
    baseline_frames: int = 30
    fit_max_evaluations: int = 60
    hold_after_frames: int = 3
    observable_m_per_rad: float = 0.01
    observable_share: float = 0.75
    misfit_angle_rad: float = 0.35

    def __post_init__(self) -> None:
        if self.rate_hz <= 0 or self.noise_factor <= 0 or self.error_factor <= 0:
            raise KinematicsError(f"{self}: rate and factors must be positive")


@dataclass(frozen=True)
class IkDiagnostics:
    """What the IK did on one frame: residual_m, the RMS distance (m) between the model's
    markers at the output pose and the measured markers the update used (NaN: none);
    outliers left out; DoFs held; whether the filter restarted or refitted; DoFs the
    update carried past a bound of the model's joint ranges, put back on it."""

    residual_m: float = float("nan")
    outliers: int = 0
    held_dofs: int = 0
    restarted: bool = False
    refitted: bool = False
    at_bound_dofs: int = 0


@dataclass(frozen=True)
class JointState:
    """Generalized coordinates of one frame: q (rad or m), qdot, qddot (per s, per s^2)."""

    frame_number: int
    q: np.ndarray
    qdot: np.ndarray
    qddot: np.ndarray
    markers_used: int
    diagnostics: IkDiagnostics = IkDiagnostics()


class MarkerIK:
    """Streaming EKF inverse kinematics on one model."""

    def __init__(self, model: BiomechModel, settings: IkSettings | None = None) -> None:
        self.model = model
        self.settings = settings or IkSettings()
        self._kalman: MarkerEkf | None = None
        self._last_frame: int | None = None
        self._diverging = 0
        self._innovation_rms: float | None = None
        self._baseline_m: float | None = None
        # per technical marker, the running mean of its distance (m) from the model at the
        # filter's pose (NaN: not yet seen): what the model cannot fit of it
        self._misfit_m = np.full(len(model.names.technical_markers), np.nan)
        self._trusted_q: np.ndarray | None = None  # the pose of the last frame not diverging
        self._events = {"outliers": 0, "restarted": False, "refitted": False}
        self._refused = np.zeros(len(model.names.technical_markers), dtype=int)
        self._observers = _dof_observers(model)
        self._unobserved = np.zeros(model.nq, dtype=int)
        self._ever_seen = np.zeros(len(model.names.technical_markers), dtype=bool)
        self._seen_last = self._ever_seen  # the markers of the previous update
        self._held = np.zeros(model.nq)
        self.outliers = 0
        self.restarts = 0
        self.held_frames = 0
        self.refits = 0
        self.frames = 0
        rotation = np.array(["_Rot" in name for name in model.names.dofs], dtype=bool)
        self._free_rotation = rotation & ~(np.isfinite(model.q_lower) | np.isfinite(model.q_upper))
        self.at_bound_frames = 0
        self._distance_sum_m = np.zeros(len(model.names.technical_markers))
        self._distance_frames = np.zeros(len(model.names.technical_markers), dtype=int)

    def marker_misfit_m(self) -> dict[str, float]:
        """Per technical marker, its mean distance (m) from the model's at the output
        pose over the frames it was measured (outliers included; NaN: never measured)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = self._distance_sum_m / self._distance_frames
        return dict(zip(self.model.names.technical_markers, mean.tolist(), strict=True))

    def counters(self) -> dict[str, int]:
        """Frames solved and the robustness counters (held_frames, at_bound_frames:
        DoF-frames)."""
        return {
            "frames": self.frames,
            "outliers": self.outliers,
            "restarts": self.restarts,
            "refits": self.refits,
            "held_frames": self.held_frames,
            "at_bound_frames": self.at_bound_frames,
        }

    @property
    def initialized(self) -> bool:
        """True once a frame had enough markers to start the EKF."""
        return self._kalman is not None

    def reset(self) -> None:
        """Start again from a least-squares fit on the next frame (the residual baseline and
        the trusted pose forgotten too; the counters kept)."""
        self._kalman = None
        self._last_frame = None
        self._diverging = 0
        self._baseline_m = None
        self._trusted_q = None

    def fit_least_squares(
        self,
        markers_m: np.ndarray,
        q0: np.ndarray | None = None,
        max_evaluations: int | None = None,
    ) -> np.ndarray:
        """`fit_pose` of this frame's markers within the joint ranges from `q0` (None: from
        every quarter turn of the root); rotations without a range within half a turn of
        `q0` (in (-pi, pi] without)."""
        fitted = fit_pose(self.model, markers_m, q0, max_evaluations)
        if q0 is None:
            return fitted
        return self._nearest_turn(fitted, np.asarray(q0, dtype=float))

    def _nearest_turn(self, q: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """The same pose, every rotation without a range the equivalent angle nearest
        `reference`'s (a bounded one stays inside its range)."""
        turns = np.round((q - reference) / (2 * np.pi))
        return np.where(self._free_rotation, q - 2 * np.pi * turns, q)

    def step(self, markers_m: np.ndarray, frame_number: int) -> JointState | None:
        """One camera frame; None until a frame has `min_markers` markers."""
        markers_m = self.model.check_markers(markers_m)
        valid = int((~np.isnan(markers_m).any(axis=1)).sum())
        if self._kalman is None:
            if valid < self.settings.min_markers:
                return None
            self._start_at(self.fit_least_squares(markers_m))
        elif self._last_frame is not None and frame_number > self._last_frame + 1:
            self._kalman.predict(min(frame_number - self._last_frame - 1, 60))
        measured = markers_m
        self._innovation_rms = None
        self._events = {"outliers": 0, "restarted": False, "refitted": False}
        if self._kalman is not None and self._last_frame is not None:
            self._refit_returning(markers_m)
            markers_m = self._without_outliers(markers_m)
        seen = ~np.isnan(markers_m[:, 0])
        self._ever_seen |= seen
        if (seen == self._ever_seen).all():  # the usual frame: every marker there is
            self._unobserved.fill(0)
        else:
            observed = self._observed(seen, self._kalman.q)
            self._unobserved = np.where(observed, 0, self._unobserved + 1)
        self._seen_last = seen
        self._kalman.update(markers_m, self._unobserved > 0)
        at_bound = int(self._kalman.constrain(self.model.q_lower, self.model.q_upper).sum())
        self._last_frame = frame_number
        modelled = self.model.technical_markers(self._kalman.q)  # at the filter's pose
        residual = _rms_distance(markers_m, modelled)
        if self._check_divergence(measured):
            modelled = self.model.technical_markers(self._kalman.q)
            residual = _rms_distance(measured, modelled)
            at_bound = 0
        elif not self._diverging:
            self._trusted_q = self._kalman.q
            if np.isfinite(residual):
                self._update_baselines(residual, markers_m, modelled)
        self.frames += 1
        self.at_bound_frames += at_bound
        q, qdot, qddot = self._kalman.q, self._kalman.qdot, self._kalman.qddot
        hold = self._unobserved >= self.settings.hold_after_frames
        held = 0
        if hold.any():
            q[hold], qdot[hold], qddot[hold] = self._held[hold], 0.0, 0.0
            self._kalman.set_state(q, qdot, qddot)  # the filter holds them too
            held = int(hold.sum())
            self.held_frames += held
        self._held = q.copy()
        if held:  # the output is not the filter's pose: its own residual
            modelled = self.model.technical_markers(q)
            residual = _rms_distance(markers_m, modelled)
        distance = np.linalg.norm(measured - modelled, axis=1)
        seen = ~np.isnan(distance)
        self._distance_sum_m[seen] += distance[seen]
        self._distance_frames += seen
        diagnostics = IkDiagnostics(
            residual, held_dofs=held, at_bound_dofs=at_bound, **self._events
        )
        return JointState(
            frame_number=frame_number,
            q=q,
            qdot=qdot,
            qddot=qddot,
            markers_used=valid,
            diagnostics=diagnostics,
        )

    def _observed(self, seen: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Per DoF, whether the seen technical markers observe it: one is on its segment
        or on a segment it carries, and they tell it apart from the other DoFs, its
        identifiability 1 / sqrt([(J^T J + e I)^-1]_jj) (J: the seen markers' Jacobian at
        q; e = (1 mm/rad)^2) at least `observable_m_per_rad`. A marker alone on a chain of
        several DoFs (the radial styloid while the forearm's other markers are hidden)
        cannot say how much pronation and how much elbow or humeral rotation it sees.
        Only the markers' absence makes a DoF unobserved: one the markers seen so far
        cannot tell apart either (two rotation axes aligned in a gimbal lock, the humerus
        near 90 deg of adduction) is not held, its EKF estimate is what there is.

        Weakly observed counts as unobserved where the model's misfit of the markers
        (the median of their running misfits) exceeds `misfit_angle_rad` times the
        identifiability, i.e. the misfit alone could move the DoF that far, and the seen
        markers give less than `observable_share` of what all markers seen so far give:
        on the real trial, the radial styloid alone (1.2-1.7 cm/rad, with the ulnar one
        2.3-2.9) let the model's misfit of it turn pronation by 60 deg within 12 frames;
        on markers the model fits (the misfit their noise) nothing changes. A DoF once
        unobserved stays so until a marker comes back (no toggling while the same markers
        are seen, as the misfit or the pose drift)."""
        carried = self._observers @ seen > 0
        if (seen == self._ever_seen).all():
            return carried
        if not (seen & ~self._seen_last).any():
            carried &= self._unobserved == 0
        jacobian = self.model.technical_markers_jacobian(q)
        s = self.settings
        full = _identifiability(jacobian[self._ever_seen])
        now = _identifiability(jacobian[seen])
        lost = now < s.observable_m_per_rad
        misfit = self._misfit_m[seen & np.isfinite(self._misfit_m)]
        if misfit.size:  # the model's misfit of these markers moves a weak DoF far
            swayed = np.median(misfit) > s.misfit_angle_rad * now
            lost |= swayed & (now < s.observable_share * full)
        return carried & ~(lost & (full >= s.observable_m_per_rad))

    def _residual(self, markers_m: np.ndarray, q: np.ndarray | None = None) -> float:
        """RMS distance (m) of the measured markers from the model's at pose q (default:
        the filter's)."""
        q = self._kalman.q if q is None else q
        return _rms_distance(markers_m, self.model.technical_markers(q))

    def _update_baselines(
        self, residual_m: float, markers_m: np.ndarray, modelled_m: np.ndarray
    ) -> None:
        """Running means of the residual the model reaches (the restart rule's reference)
        and of each marker's misfit (the outlier rule's), from this frame's update
        (modelled_m: the model's markers at the filter's pose)."""
        rate = 1.0 / self.settings.baseline_frames
        if self._baseline_m is None:
            self._baseline_m = residual_m
        else:
            self._baseline_m += (residual_m - self._baseline_m) * rate
        distance = np.linalg.norm(markers_m - modelled_m, axis=1)
        seen = ~np.isnan(distance)
        first = seen & np.isnan(self._misfit_m)
        self._misfit_m[first] = distance[first]
        again = seen & ~first
        self._misfit_m[again] += (distance[again] - self._misfit_m[again]) * rate

    def _refit_returning(self, markers_m: np.ndarray) -> None:
        """Markers back on held DoFs: the pose restarts from a least-squares fit.

        While DoFs were held, the filter's own state for them went where its
        constant-acceleration prediction carried it, and the DoFs that carry them
        (humeral rotation while the forearm was hidden) drifted, weakly observed: an
        update from there refuses the returning markers as outliers and can flip a
        joint into another solution (measured on the demo session: elbow and humeral
        rotation 150-250 deg off for a second after a 10-frame forearm occlusion). So
        the pose is fitted to this frame's markers (`fit_least_squares`), the held DoFs
        starting from their held values, and the filter goes on from it, those DoFs
        with zero velocity and acceleration (counted: `refits`).
        """
        held = self._unobserved >= self.settings.hold_after_frames
        if not held.any():
            return
        seen = ~np.isnan(markers_m[:, 0])
        if not (held & self._observed(seen, self._kalman.q)).any():
            return
        start = self._kalman.q
        start[held] = self._held[held]
        q = self.fit_least_squares(markers_m, start, self.settings.fit_max_evaluations)
        qdot, qddot = self._kalman.qdot, self._kalman.qddot
        qdot[held], qddot[held] = 0.0, 0.0
        self._kalman.set_state(q, qdot, qddot)
        self._held = q.copy()
        self._unobserved[:] = 0
        self.refits += 1
        self._events["refitted"] = True

    def _without_outliers(self, markers_m: np.ndarray) -> np.ndarray:
        """The markers farther from the EKF's predicted positions than `outlier_m` beyond
        their own misfit set to NaN (a marker the model never fits closer than 15 cm, e.g.
        mapped onto a landmark the model carries elsewhere, is not an outlier on every
        frame: refusing and retaking it moved the pose by 10-60 deg each time)."""
        dt = 1.0 / self.settings.rate_hz
        step = self._kalman.qdot + (0.5 * dt) * self._kalman.qddot
        predicted = self.model.technical_markers(self._kalman.q + dt * step)
        difference = markers_m - predicted
        squared = np.einsum("ij,ij->i", difference, difference)
        seen = squared[~np.isnan(squared)]
        enough = seen.size >= self.settings.min_markers
        self._innovation_rms = float(np.sqrt(seen.mean())) if enough else None
        distance = np.sqrt(squared)
        far = distance > self.settings.outlier_m + np.nan_to_num(self._misfit_m)
        # (NaN distances compare False)
        # a marker refused a few frames in a row is right and the model wrong (e.g. a
        # segment that drifted while its markers were hidden): take it again
        self._refused = np.where(far, self._refused + 1, 0)
        far &= self._refused <= self.settings.outlier_frames
        if far.any():
            markers_m = markers_m.copy()
            markers_m[far] = np.nan
            self.outliers += int(far.sum())
            self._events["outliers"] = int(far.sum())
        return markers_m

    def _check_divergence(self, markers_m: np.ndarray) -> bool:
        """Restart from a least-squares fit after `restart_frames` frames in a row whose
        markers (all of them, outliers included) were `restart_m` farther from the EKF's
        prediction than the residual baseline; True if it did. The fit starts from the
        current pose and from the last trusted one (before the run of diverging frames:
        the filter may have wandered far meanwhile); the trusted one's fit wins unless the
        other's residual is more than 10 % lower (equivalent poses, e.g. a thorax turned by
        (180, 180, yaw - 180) deg, fit equally well), its rotations the equivalent angles
        nearest the current pose."""
        if self._innovation_rms is None:
            return False
        limit = self.settings.restart_m + (self._baseline_m or 0.0)
        self._diverging = self._diverging + 1 if self._innovation_rms > limit else 0
        if self._diverging < self.settings.restart_frames:
            return False
        current = self._kalman.q
        starts = [current] if self._trusted_q is None else [current, self._trusted_q]
        fits = [
            self.fit_least_squares(markers_m, q, self.settings.fit_max_evaluations) for q in starts
        ]
        residuals = [self._residual(markers_m, q) for q in fits]
        best = fits[-1] if residuals[-1] <= 1.1 * residuals[0] else fits[0]
        # the fit is this frame's pose: no EKF update on top (a new filter's first update
        # on markers it cannot fit threw the pose several turns)
        self._start_at(self._nearest_turn(best, current))
        self._diverging = 0
        self.restarts += 1
        self._events["restarted"] = True
        return True

    def _start_at(self, q0: np.ndarray) -> None:
        """A new filter at pose q0, at rest."""
        self._unobserved[:] = 0
        s = self.settings
        self._kalman = MarkerEkf(self.model, s.rate_hz, s.noise_factor, s.error_factor, q0)


class ResidualHistogram:
    """Per-frame residuals (m) of a run of any length in bounded memory: counts per
    BIN_M up to 1 m (beyond: the last bin), for their median and p95 to 0.1 mm."""

    BIN_M = 1e-4
    BINS = 10_000

    def __init__(self) -> None:
        self.counts = np.zeros(self.BINS + 1, dtype=np.int64)

    def add(self, residual_m: float) -> None:
        """One frame's residual (NaN: none)."""
        if np.isfinite(residual_m):
            self.counts[min(int(residual_m / self.BIN_M), self.BINS)] += 1

    def percentile_mm(self, q: float) -> float:
        """The q-th percentile (mm) of the residuals added, the middle of its bin."""
        total = int(self.counts.sum())
        if not total:
            return float("nan")
        index = int(np.searchsorted(np.cumsum(self.counts), q / 100.0 * total))
        return (index + 0.5) * self.BIN_M * 1e3


def ik_summary(
    counters: dict[str, int],
    residuals_m: list[float] | ResidualHistogram,
    misfit_m: dict[str, float] | None = None,
    unfitted_m: float = IkSettings.outlier_m,
) -> dict:
    """`MarkerIK.counters()` with the median and p95 (mm) of per-frame residuals (m; a
    list, or a `ResidualHistogram` for a run of any length) and,
    given `MarkerIK.marker_misfit_m()`, `marker_misfit_mm` (every marker) and `unfitted`:
    the markers whose mean misfit exceeds `unfitted_m` (m), worst first: a marker the model
    never brings near (a mapping onto another landmark, a model not scaled to the
    subject), not noise."""
    if isinstance(residuals_m, ResidualHistogram):
        median, p95 = residuals_m.percentile_mm(50.0), residuals_m.percentile_mm(95.0)
    else:
        finite = np.asarray(residuals_m, dtype=float)
        finite = finite[np.isfinite(finite)]
        nan = float("nan")
        median = float(np.median(finite)) * 1e3 if finite.size else nan
        p95 = float(np.percentile(finite, 95)) * 1e3 if finite.size else nan
    summary = {**counters, "residual_median_mm": median, "residual_p95_mm": p95}
    if misfit_m is not None:
        summary["marker_misfit_mm"] = {k: round(v * 1e3, 1) for k, v in misfit_m.items()}
        far = sorted((v, k) for k, v in misfit_m.items() if v > unfitted_m)
        summary["unfitted"] = {k: round(v * 1e3, 1) for v, k in reversed(far)}
    return summary


def ik_summary_text(summary: dict) -> str:
    """One line of an `ik_summary` (and its markers the model does not fit, if any)."""
    line = (
        f"marker residual {summary['residual_median_mm']:.1f} mm median,"
        f" {summary['residual_p95_mm']:.1f} mm p95; {summary['restarts']} restarts,"
        f" {summary['refits']} refits, {summary['outliers']} outliers left out,"
        f" {summary['held_frames']} held DoF-frames,"
        f" {summary['at_bound_frames']} DoF-frames put on a joint range's bound"
    )
    if summary.get("unfitted"):
        far = ", ".join(f"{k} {v:.0f} mm" for k, v in summary["unfitted"].items())
        line += (
            f"; markers the model never fits (mean distance): {far} - check the mapping"
            " (each on the model marker of its landmark?) and scale the model"
        )
    return line


def _dof_observers(model: BiomechModel) -> np.ndarray:
    """(nq, n_technical) 0/1: the technical markers on each DoF's segment or on the
    segments it carries."""
    b = model.biorbd
    segments = [b.segment(i) for i in range(b.nbSegment())]
    parent = {s.name().to_string(): s.parent().to_string() for s in segments}

    def carried_by(segment: str, ancestor: str) -> bool:
        while segment in parent:
            if segment == ancestor:
                return True
            segment = parent[segment]
        return False

    technical = [b.marker(i) for i in range(b.nbMarkers()) if b.marker(i).isTechnical()]
    rows = []
    for s in segments:
        name = s.name().to_string()
        row = [int(carried_by(m.parent().to_string(), name)) for m in technical]
        rows += [row] * s.nbDof()
    return np.array(rows, dtype=np.int64).reshape(-1, len(technical))
