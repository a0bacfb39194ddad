"""EMG-informed static optimization (paper Eq. 4) as the exact QP it is.

At fixed (q, qdot) and with affine muscles (rigid tendons, `hilldegroote`),
muscle forces are f = k * a + f_pas, so the muscle torques are
tau_m = R^T f = A a + c with R = -dL/dq the moment arms (n_muscles, nq).
Variables x = [a (n_muscles), tau_res (nq)]; the problem

    min  w_emg sum_informed (a_i - emg_i)^2 + w_a sum_other a_i^2
       + w_tau ||tau - (A a + c + tau_res)||^2 + w_res ||tau_res||^2
    s.t. 0 <= a <= 1,  -res_bound <= tau_res <= res_bound

is a box-constrained convex QP: 0.5 x' H x + g' x. Default weights keep the
paper's ratios (tau 1e9, EMG 1e12, activation 1e3, residual 1e7) divided by
1e9 for conditioning. Solvers: `daqp` (dense dual active set, exact; the
default, chosen by `benchmarks/bench_biomech.py`) and `osqp` (ADMM with warm
start and solution polishing).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biomech_pipeline.model import BiomechModel, ModelError

# rgbd_msgs/MuscleForces status values
STATUS_SOLVED = 0
STATUS_INACCURATE = 1
STATUS_FAILED = 2


class OptimizationError(ValueError):
    """Bad settings or inputs of the static optimization."""


@dataclass(frozen=True)
class SoSettings:
    """Weights (dimensionless), residual bound (N m, per DoF unless overridden) and solver.

    root_residual_bound applies to DoFs named in `unbounded_dofs` (e.g. a free
    thorax, which no muscle actuates); osqp_eps is OSQP's abs/rel tolerance.
    """

    w_emg: float = 1e3
    w_activation: float = 1e-6
    w_torque: float = 1.0
    w_residual: float = 1e-2
    residual_bound_nm: float = 5.0
    root_residual_bound: float = 1e4
    unbounded_dofs: tuple[str, ...] = (
        "thorax_TransX",
        "thorax_TransY",
        "thorax_TransZ",
        "thorax_RotX",
        "thorax_RotY",
        "thorax_RotZ",
    )
    solver: str = "daqp"
    osqp_eps: float = 1e-6

    def __post_init__(self) -> None:
        weights = (self.w_emg, self.w_activation, self.w_torque, self.w_residual)
        if min(weights) <= 0:
            raise OptimizationError(f"weights {weights} must all be positive")
        if self.residual_bound_nm < 0:
            raise OptimizationError(f"residual_bound_nm = {self.residual_bound_nm} must be >= 0")
        if self.solver not in ("daqp", "osqp"):
            raise OptimizationError(f"solver {self.solver!r}; expected 'daqp' or 'osqp'")


@dataclass(frozen=True)
class QpProblem:
    """0.5 x' hessian x + gradient' x, lower <= x <= upper; x = [a, tau_res]."""

    hessian: np.ndarray
    gradient: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    constant: float


@dataclass(frozen=True)
class SoResult:
    """Solution: activation (n_muscles,), force_n (n_muscles,), residual (nq,) N m."""

    activation: np.ndarray
    force_n: np.ndarray
    residual: np.ndarray
    muscle_torque: np.ndarray
    status: int
    cost: float
    iterations: int


@dataclass(frozen=True)
class MuscleTerms:
    """Affine muscle torque model at one state: tau_m = A a + c; forces f = k a + f_pas."""

    a_matrix: np.ndarray
    c_vector: np.ndarray
    gain_n: np.ndarray
    passive_n: np.ndarray


def muscle_terms(model: BiomechModel, q: np.ndarray, qdot: np.ndarray) -> MuscleTerms:
    """Moment-arm and force terms of every muscle at (q, qdot) (two force evaluations)."""
    m = model.biorbd
    m.updateMuscles(model.q_vector.fill(q), model.qdot_vector.fill(qdot), True)
    passive = m.muscleForces(model.states_at_zero).to_array()
    gain = m.muscleForces(model.states_at_one).to_array() - passive
    moment_arms = -m.musclesLengthJacobian().to_array()  # (n_muscles, nq)
    return MuscleTerms(moment_arms.T * gain[None, :], moment_arms.T @ passive, gain, passive)


class StaticOptimization:
    """Per-frame EMG-informed static optimization on one model."""

    def __init__(
        self,
        model: BiomechModel,
        informed_muscles: tuple[str, ...] = (),
        settings: SoSettings | None = None,
    ) -> None:
        model.require_affine_muscles()
        self.model = model
        self.settings = settings or SoSettings()
        unknown = [name for name in informed_muscles if name not in model.names.muscles]
        if unknown:
            raise ModelError(
                f"EMG-informed muscles {unknown} are not in the model; muscles:"
                f" {', '.join(model.names.muscles)}"
            )
        self.informed = tuple(informed_muscles)
        self._informed_index = np.array(
            [model.names.muscles.index(n) for n in informed_muscles], dtype=int
        )
        nm, nq = model.n_muscles, model.nq
        bounds = np.array(
            [
                self.settings.root_residual_bound
                if dof in self.settings.unbounded_dofs
                else self.settings.residual_bound_nm
                for dof in model.names.dofs
            ]
        )
        self.lower = np.concatenate([np.zeros(nm), -bounds])
        self.upper = np.concatenate([np.ones(nm), bounds])
        diagonal = np.full(nm, self.settings.w_activation)
        diagonal[self._informed_index] = self.settings.w_emg
        self._diagonal = np.concatenate([diagonal, np.full(nq, self.settings.w_residual)])
        self._previous: np.ndarray | None = None
        self._daqp = None
        self._osqp = None

    def problem(
        self, terms: MuscleTerms, tau: np.ndarray, emg: np.ndarray | None = None
    ) -> QpProblem:
        """The QP for torques `tau` (nq,) and normalized EMG of the informed muscles."""
        s = self.settings
        nm = self.model.n_muscles
        a = terms.a_matrix
        d = np.asarray(tau, dtype=np.float64) - terms.c_vector
        # 2 w_tau B'B + 2 diag(D) with B = [A, I], filled block by block
        hessian = np.empty((nm + self.model.nq,) * 2)
        hessian[:nm, :nm] = a.T @ a
        hessian[:nm, nm:] = a.T
        hessian[nm:, :nm] = a
        hessian[nm:, nm:] = np.eye(self.model.nq)
        hessian *= 2.0 * s.w_torque
        hessian.flat[:: hessian.shape[0] + 1] += 2.0 * self._diagonal
        gradient = -2.0 * s.w_torque * np.concatenate([a.T @ d, d])
        constant = s.w_torque * float(d @ d)
        if self.informed:
            target = np.zeros(nm)
            if emg is not None:
                emg = np.asarray(emg, dtype=np.float64)
                if emg.shape != (len(self.informed),):
                    raise OptimizationError(
                        f"emg has shape {emg.shape}; expected ({len(self.informed)},) for"
                        f" {self.informed}"
                    )
                target[self._informed_index] = np.where(np.isnan(emg), 0.0, emg)
            gradient[:nm] -= 2.0 * s.w_emg * target
            constant += s.w_emg * float(target @ target)
        return QpProblem(hessian, gradient, self.lower, self.upper, constant)

    def solve(
        self, q: np.ndarray, qdot: np.ndarray, tau: np.ndarray, emg: np.ndarray | None = None
    ) -> SoResult:
        """Activations, forces and residuals for one frame."""
        terms = muscle_terms(self.model, q, qdot)
        qp = self.problem(terms, tau, emg)
        if self.settings.solver == "daqp":
            x, status, iterations = self._solve_daqp(qp)
        else:
            x, status, iterations = self._solve_osqp(qp)
        nm = self.model.n_muscles
        if x is None:
            nan_m, nan_q = np.full(nm, np.nan), np.full(self.model.nq, np.nan)
            return SoResult(nan_m, nan_m, nan_q, nan_q, STATUS_FAILED, float("nan"), iterations)
        x = np.clip(x, qp.lower, qp.upper)
        self._previous = x
        activation, residual = x[:nm], x[nm:]
        cost = float(0.5 * x @ qp.hessian @ x + qp.gradient @ x + qp.constant)
        return SoResult(
            activation=activation,
            force_n=terms.gain_n * activation + terms.passive_n,
            residual=residual,
            muscle_torque=terms.a_matrix @ activation + terms.c_vector,
            status=status,
            cost=cost,
            iterations=iterations,
        )

    def _solve_daqp(self, qp: QpProblem) -> tuple[np.ndarray | None, int, int]:
        import daqp

        # one workspace for the stream: set up once (the bounds never change), then each
        # frame updates H and f and starts from the previous frame's active set
        if self._daqp is None:
            self._daqp = daqp.Model()
            empty = np.zeros((0, qp.gradient.size))
            self._daqp.setup(qp.hessian, qp.gradient, empty, qp.upper, qp.lower)
        else:
            self._daqp.update(H=qp.hessian, f=qp.gradient)
        x, _, exitflag, info = self._daqp.solve()
        iterations = int(info.get("iterations", 0)) if isinstance(info, dict) else 0
        if exitflag < 0:
            self._daqp = None  # start the next frame from scratch
            return None, STATUS_FAILED, iterations
        return np.asarray(x), STATUS_SOLVED, iterations

    def _solve_osqp(self, qp: QpProblem) -> tuple[np.ndarray | None, int, int]:
        import osqp
        from scipy import sparse

        n = qp.gradient.size
        if self._osqp is None:
            # a dense upper-triangular pattern, so every frame updates the same entries
            pattern = sparse.triu(np.ones((n, n)), format="csc")
            self._upper_rows = pattern.indices
            self._upper_cols = np.repeat(np.arange(n), np.diff(pattern.indptr))
            pattern.data = qp.hessian[self._upper_rows, self._upper_cols]
            self._osqp = osqp.OSQP()
            self._osqp.setup(
                pattern,
                qp.gradient,
                sparse.identity(n, format="csc"),
                qp.lower,
                qp.upper,
                eps_abs=self.settings.osqp_eps,
                eps_rel=self.settings.osqp_eps,
                polishing=True,
                warm_starting=True,
                verbose=False,
                max_iter=4000,
            )
        else:
            self._osqp.update(Px=qp.hessian[self._upper_rows, self._upper_cols], q=qp.gradient)
            if self._previous is not None:
                self._osqp.warm_start(x=self._previous)
        result = self._osqp.solve(raise_error=False)
        status_text = str(result.info.status)
        iterations = int(result.info.iter)
        if result.x is None or "solved" not in status_text or np.isnan(result.x).any():
            return None, STATUS_FAILED, iterations
        status = STATUS_SOLVED if status_text == "solved" else STATUS_INACCURATE
        return np.asarray(result.x), status, iterations
