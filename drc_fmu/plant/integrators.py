"""Time integrators for the stiff flexible-link model at the 1 ms communication step.

Two integrators, one per fidelity level:

`GeneralizedAlpha`
    Chung-Hulbert generalized-alpha in the form of Arnold & Bruls (2007) for
    ``M(x) x'' = f(x, x') + g(t)`` (nonlinear ERLS, the default). The dynamic
    equation is enforced exactly at the end of every step, so the step-end
    accelerations, strains and energy are consistent with the state; the
    algorithmic acceleration ``a`` carries the numerical damping. With the
    spectral radius at infinity ``rho_inf`` the parameters are

        alpha_m = (2 rho - 1) / (rho + 1),  alpha_f = rho / (rho + 1),
        gamma = 1/2 + alpha_f - alpha_m,    beta = (gamma + 1/2)^2 / 4,

    second-order accurate, unconditionally stable for linear problems, with
    high-frequency dissipation set by ``rho_inf`` and minimal low-frequency
    damping. The modes of the four-bar span ~50 rad/s to ~4e4 rad/s, i.e.
    omega h from 0.05 to 40 at h = 1 ms: the top modes cannot be resolved
    and must not ring, the bottom ones must be reproduced. rho_inf = 0.85
    damps everything with omega h >> 1 by a factor 0.85 per step
    (~1e-70 per second), while the added damping ratio of the 60 rad/s mode
    stays below 1e-5 (see docs/plant-dynamics.md).

    Newton iterations use the model tangent (``C_t``, ``K_t``, ignoring the
    derivative of M, so it is a quasi-Newton method that converges linearly
    with a tiny rate). The iteration matrix ``M + gamma' C_t + beta' K_t`` is
    inverted once and reused across steps while the iterations contract
    fast; it is refreshed when they do not (or when the step length changes).

`ExactZOH`
    Exact zero-order-hold discretization ``z+ = Phi z + Gamma w`` of a linear
    time-invariant system ``z' = A z + B w`` with ``w`` held over the step,
    from one matrix exponential of the augmented matrix ``[[A, B], [0, 0]] h``,
    cached by step length. Used for the linearized plant with the current-lag
    state inside ``z``, so the lag response within a step is exact too.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from scipy.linalg import expm

DEFAULT_RHO_INF = 0.85
"""Spectral radius at infinite frequency: damps unresolved modes, keeps the low ones."""


def alpha_parameters(rho_inf: float) -> tuple[float, float, float, float]:
    """Generalized-alpha coefficients (alpha_m, alpha_f, gamma, beta) for `rho_inf` in [0, 1]."""
    if not 0.0 <= rho_inf <= 1.0:
        raise ValueError(f"rho_inf = {rho_inf!r} must be in [0, 1]")
    alpha_m = (2.0 * rho_inf - 1.0) / (rho_inf + 1.0)
    alpha_f = rho_inf / (rho_inf + 1.0)
    gamma = 0.5 + alpha_f - alpha_m
    beta = 0.25 * (gamma + 0.5) ** 2
    return alpha_m, alpha_f, gamma, beta


REFRESH_REACH = 1.0
"""Farthest a Newton iterate may be from the step start [m or rad] to refresh the iteration matrix
there: no step of this mechanism moves a node by a metre or the crank by a radian (its links are
0.4-0.6 m, its whole range 5.5 rad); an iterate that did has diverged."""


class ConvergenceError(RuntimeError):
    """Newton iterations of a step did not converge."""


class GeneralizedAlpha:
    """Generalized-alpha integrator with a reused quasi-Newton iteration matrix.

    Parameters
    ----------
    evaluate : callable
        ``evaluate(x, v) -> (M, f)``: mass matrix (n, n) and generalized force
        (n,) without the external load, so that ``M x'' = f + load``.
    tangent : callable
        ``tangent(x, v) -> (C_t, K_t)`` with ``C_t ~ -df/dv``, ``K_t ~ -df/dx``.
    x, v : array_like
        Initial positions and velocities (n,).
    load : array_like
        External load (n,) at the initial time (for the initial acceleration).
    rho_inf : float
        Spectral radius at infinity, in [0, 1].
    tol : float
        Newton stops when the largest position correction is below `tol`
        (in the units of x: m and rad).
    max_iter : int
        Iterations before the iteration matrix is refreshed and the step is
        retried once; a second failure raises `ConvergenceError`.
    refresh_ratio : float
        Refresh the iteration matrix when one iteration reduces the
        correction by less than this factor.
    extrapolate : float
        Newton predictor ``x''_{n+1} = x''_n + extrapolate (x''_n - x''_{n-1})``
        (1: linear extrapolation, 0: constant acceleration).
    acc : array_like, optional
        The initial acceleration (n,) when the caller has it already (the consistent one under
        `load`, as `reset` computes it: `drc_fmu.plant.prepared.static_state`); saves one model
        evaluation and solve.
    """

    def __init__(self, evaluate: Callable, tangent: Callable, x, v, load, *, rho_inf=DEFAULT_RHO_INF,
                 tol=1e-8, max_iter=6, refresh_ratio=0.1, extrapolate=1.0, acc=None):
        self.evaluate = evaluate
        self.tangent = tangent
        self.alpha_m, self.alpha_f, self.gamma, self.beta = alpha_parameters(rho_inf)
        self.rho_inf = rho_inf
        self.tol = tol
        self.max_iter = max_iter
        self.refresh_ratio = refresh_ratio
        self.extrapolate = extrapolate
        self._matrix = None
        self._matrix_h = None
        self._inverses = {}
        self._coefficients = {}
        self.stats = {"steps": 0, "iterations": 0, "refreshes": 0}
        self.reset(x, v, load, acc)

    def reset(self, x, v, load, acc=None) -> None:
        """Restart from (x, v) with the consistent acceleration under `load` (or `acc` if given)."""
        self.x = np.array(x, dtype=float)
        self.v = np.array(v, dtype=float)
        if acc is None:
            mass, force = self.evaluate(self.x, self.v)
            acc = np.linalg.solve(mass, force + load)
        self.acc = np.array(acc, dtype=float)
        self.acc_prev = self.acc.copy()
        self.a = self.acc.copy()

    def state(self) -> tuple:
        """Copy of everything a step depends on: (x, v, x'', previous x'', a) and the iteration matrix.

        The cached quasi-Newton matrix is part of it so that a restored run
        repeats the original bit for bit (FMU state save/restore).
        """
        arrays = tuple(s.copy() for s in (self.x, self.v, self.acc, self.acc_prev, self.a))
        matrix = None if self._matrix is None else self._matrix.copy()
        inverses = {k: m.copy() for k, m in self._inverses.items()}
        return arrays + (matrix, self._matrix_h, inverses)

    def set_state(self, state) -> None:
        self.x, self.v, self.acc, self.acc_prev, self.a = (np.array(s, dtype=float) for s in state[:5])
        matrix, self._matrix_h, inverses = state[5:]
        self._matrix = None if matrix is None else matrix.copy()
        self._inverses = {k: m.copy() for k, m in inverses.items()}

    def _refresh(self, x, v, h) -> None:
        mass, _ = self.evaluate(x, v)
        damping, stiffness = self.tangent(x, v)
        scale = (1.0 - self.alpha_f) / (1.0 - self.alpha_m)
        self._matrix = mass + (h * self.gamma * scale) * damping + (h * h * self.beta * scale) * stiffness
        self._matrix_h = h
        self._inverses = {}
        self.stats["refreshes"] += 1

    def _inverse_for(self, slope: float) -> np.ndarray:
        """Inverse iteration matrix with the drive's -dT/domega `slope` on the last coordinate."""
        found = self._inverses.get(slope)
        if found is None:
            scale = (1.0 - self.alpha_f) / (1.0 - self.alpha_m)
            matrix = self._matrix.copy()
            matrix[-1, -1] += self._matrix_h * self.gamma * scale * slope
            if len(self._inverses) > 4:
                self._inverses.clear()
            found = self._inverses[slope] = np.linalg.inv(matrix)
        return found

    def step(self, h: float, load, drive=None) -> int:
        """Advance by `h` [s]; return the number of iterations.

        Parameters
        ----------
        h : float
            Step length [s].
        load : (n,) array
            External load at the step end.
        drive : callable, optional
            ``drive(v_last) -> (torque, slope)``: a step-end load on the last
            coordinate (the crank) that depends on its step-end velocity, with
            ``slope = -d torque / d v_last >= 0`` (the drive's speed loop),
            treated implicitly.
        """
        coefficients = self._coefficients.get(h)
        if coefficients is None:
            am, af, gamma, beta = self.alpha_m, self.alpha_f, self.gamma, self.beta
            scale = (1.0 - af) / (1.0 - am)
            coefficients = self._coefficients[h] = (
                af / (1.0 - am), am / (1.0 - am), h * h * (0.5 - beta), h * h * beta, h * (1.0 - gamma),
                h * gamma, h * h * beta * scale, h * gamma * scale, scale)
        c_acc, c_a, cx_a, cx_known, cv_a, cv_known, dx_dacc, dv_dacc, scale = coefficients
        # Parts of a_{n+1}, x_{n+1}, v_{n+1} known before the iterations (acc_{n+1} enters linearly).
        a_known = c_acc * self.acc - c_a * self.a
        x_known = self.x + h * self.v + cx_a * self.a + cx_known * a_known
        v_known = self.v + cv_a * self.a + cv_known * a_known
        predictor = self.acc + self.extrapolate * (self.acc - self.acc_prev)
        if self._matrix is None or self._matrix_h != h:
            self._refresh(x_known + dx_dacc * predictor, v_known + dv_dacc * predictor, h)
        tol_acc = self.tol / dx_dacc  # the test is on the position correction
        evaluate = self.evaluate
        for attempt in range(3):
            acc = predictor.copy() if attempt == 0 else self.acc.copy()
            previous = np.inf
            limit = self.max_iter * (1 + attempt)
            for iteration in range(1, limit + 1):
                x = x_known + dx_dacc * acc
                v = v_known + dv_dacc * acc
                mass, force = evaluate(x, v)
                force += load
                force -= mass @ acc
                slope = 0.0
                if drive is not None:
                    torque, slope = drive(v[-1])
                    force[-1] += torque
                correction = self._inverse_for(slope) @ force
                acc += correction
                size = max(correction.max(), -correction.min())
                if size <= tol_acc:
                    break
                if size > self.refresh_ratio * previous and attempt == 0:
                    break  # contracting too slowly: refresh and retry
                previous = size
            self.stats["iterations"] += iteration
            if size <= tol_acc:
                break
            # Refresh at the best estimate of the step end, unless the iterations ran away from
            # the step start (non-finite, or farther than REFRESH_REACH): a matrix refreshed at such
            # a point is so large that every later correction is ~0 and the step "converges" on
            # nonsense; refresh at the step start then. Retry from the old acceleration.
            if np.all(np.isfinite(x)) and np.abs(x - self.x).max() <= REFRESH_REACH:
                self._refresh(x, v, h)
            else:
                self._refresh(self.x, self.v, h)
        else:
            raise ConvergenceError(f"generalized-alpha Newton did not converge in {limit} iterations "
                                   f"(last position correction {size * dx_dacc:.3e} m, tol {self.tol:.1e} m) "
                                   f"at step h = {h:g} s")
        self.a = a_known + scale * acc
        self.acc_prev = self.acc
        self.x = x_known + dx_dacc * acc
        self.v = v_known + dv_dacc * acc
        self.acc = acc
        self.stats["steps"] += 1
        return iteration


class ExactZOH:
    """Exact zero-order-hold discretization of ``z' = A z + B w``, cached by step length.

    Parameters
    ----------
    A : (m, m) array
    B : (m, p) array
    """

    def __init__(self, A, B):
        self.A = np.asarray(A, dtype=float)
        self.B = np.asarray(B, dtype=float)
        self._cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    def matrices(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        """(Phi, Gamma) for step `h` [s]: z(t + h) = Phi z(t) + Gamma w."""
        found = self._cache.get(h)
        if found is None:
            m, p = self.B.shape
            augmented = np.zeros((m + p, m + p))
            augmented[:m, :m] = self.A * h
            augmented[:m, m:] = self.B * h
            exponential = expm(augmented)
            found = (exponential[:m, :m].copy(), exponential[:m, m:].copy())
            if len(self._cache) > 16:  # step lengths of a run are few; bound memory anyway
                self._cache.clear()
            self._cache[h] = found
        return found

    def step(self, z, w, h: float) -> np.ndarray:
        phi, gamma = self.matrices(h)
        return phi @ z + gamma @ w
