"""Identification of the 2R arm's base dynamic parameters from joint states and efforts.

numpy only, no ROS. The model of :mod:`arm2r.dynamics` is linear in nine base parameters
(docs/derivation.md, section 8), with ``l1``, ``l2``, gravity and ``coulomb_eps`` known:

    tau = Y(q, qd, qdd) theta,
    theta = (a1, a2, a3, kg1, kg2, b1, b2, fc1, fc2)

``a1 = I1 + I2 + m1 r1^2 + m2 (l1^2 + r2^2)``, ``a2 = m2 l1 r2``, ``a3 = I2 + m2 r2^2``
(kg m^2), the static moments ``kg1 = m1 r1 + m2 l1``, ``kg2 = m2 r2`` (kg m), viscous
``b_i`` (N m s/rad) and Coulomb ``fc_i`` (N m) friction ``f_i = b_i qd_i + fc_i
tanh(qd_i / coulomb_eps)``. Relative joint angles (rad), rates rad/s, torques N m, time s.

The estimate never forms qdd. It uses the momentum form ``tau = dp/dt - C^T qd + g + f`` with
``p = M(q) qd`` (both sides linear in theta and functions of q, qd only) and filters both sides
with the same low-pass ``F(s) = w^2 / (s + w)^2``: ``F[dp/dt] = w (L - L L)[p - p(t0)]`` with
``L = w / (s + w)``, all filters starting from zero at the first sample. ``L`` is discretised
exactly for inputs linear between samples (or held, for an effort held over each step), so
the samples need not be uniform; the columns are evaluated at 4 points per interval (q on the
cubic through the samples with slopes qd), not interpolated, so that they too are nearly
linear over each filter step. Weighted least squares then gives theta, per-joint noise
weights from the residuals, and standard errors that account for the filtered residuals being
correlated in time (a white equation error carried through the filter, or the Newey-West
estimate where larger). :func:`physical_parameters` maps theta to a consistent
:class:`arm2r.model.ArmParams`.

Example:
    >>> import numpy as np
    >>> from arm2r.dynamics import inverse_dynamics
    >>> p = ArmParams(b1=0.1, fc2=0.2)
    >>> Y = regressor(p, (0.1, 0.2), (1.0, -1.0), (0.5, 0.0))
    >>> bool(np.allclose(Y @ base_parameters(p), inverse_dynamics(p, (0.1, 0.2), (1.0, -1.0),
    ...                                                          (0.5, 0.0)), atol=1e-12))
    True
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from arm2r.inputs import as_batch, as_batches, as_number
from arm2r.model import ArmParams

__all__ = [
    'BASE_NAMES', 'IdentificationResult', 'base_parameters', 'filtered_regression', 'identify',
    'momentum_regressor', 'physical_parameters', 'regressor',
]

#: Names of the base parameters, in the order of theta and of the regressor's columns.
BASE_NAMES = ('a1', 'a2', 'a3', 'kg1', 'kg2', 'b1', 'b2', 'fc1', 'fc2')
N_THETA = len(BASE_NAMES)
_FRICTION = {1: ('b1', 'fc1'), 2: ('b2', 'fc2')}
#: Newey-West lags in filter time constants 1 / w: F's impulse response w^2 t exp(-w t) has
#: decayed to ~1e-5 of its peak by then.
LAG_TIME_CONSTANTS = 15.0
#: Relative size of a bound violation :func:`physical_parameters` takes for rounding (no warning).
ROUNDING = 1e-9
#: Points per sample interval the filters run on (:func:`filtered_regression`): with 4 the
#: noise-free estimate of the 100 Hz excitation bag moved from 0.7 % to 0.1 % off (b1).
SUBSTEPS = 4
#: Most points per interval accepted (memory is ~ CHUNK * substeps rows of 38 columns).
MAX_SUBSTEPS = 64
#: Sample intervals refined and filtered at a time: memory stays ~ CHUNK * SUBSTEPS rows.
CHUNK = 20_000


# --------------------------------------------------------------------------- the linear model

def base_parameters(p: ArmParams) -> np.ndarray:
    """theta = (a1, a2, a3, kg1, kg2, b1, b2, fc1, fc2) of ``p`` (SI units, see the module).

    Example:
        >>> base_parameters(ArmParams(l1=1.0, l2=0.8, m1=1.0, m2=0.8)).round(6).tolist()
        [1.304, 0.32, 0.170667, 1.3, 0.32, 0.0, 0.0, 0.0, 0.0]
    """
    m1, m2, l1, r1, r2 = p.m1, p.m2, p.l1, p.r1, p.r2
    a3 = p.I2 + m2 * r2 * r2
    return np.array((p.I1 + m1 * r1 * r1 + m2 * l1 * l1 + a3, m2 * l1 * r2, a3,
                     m1 * r1 + m2 * l1, m2 * r2, p.b1, p.b2, p.fc1, p.fc2))


def _state(q, qd, qdd=None):
    names, values = ('q', 'qd'), (q, qd)
    if qdd is not None:
        names, values = (*names, 'qdd'), (*values, qdd)
    arrays = as_batches(names, values)
    return arrays[0].shape[:-1], [a[..., i] for a in arrays for i in (0, 1)]


def _gravity_columns(p_known: ArmParams, q1, q2):
    """``(gx s1 - gy c1, gx s12 - gy c12)`` (m/s^2): the kg1 and kg2 columns of g = dV/dq."""
    gx, gy = p_known.gravity
    q12 = q1 + q2
    return gx * np.sin(q1) - gy * np.cos(q1), gx * np.sin(q12) - gy * np.cos(q12)


def _rest_columns(p_known: ArmParams, q1, q2, v1, v2, out) -> None:
    """``-C^T qd + g + f`` as columns of theta into ``out`` (..., 2, 9) (N m).

    ``-C^T qd = (0, a2 s2 qd1 (qd1 + qd2))``; ``g`` and ``f`` as in :func:`regressor`.
    """
    grav1, grav12 = _gravity_columns(p_known, q1, q2)
    inv_eps = 1.0 / p_known.coulomb_eps
    out[..., 0, 3] = grav1
    out[..., 0, 4] = grav12
    out[..., 0, 5] = v1
    out[..., 0, 7] = np.tanh(v1 * inv_eps)
    out[..., 1, 1] = np.sin(q2) * v1 * (v1 + v2)
    out[..., 1, 4] = grav12
    out[..., 1, 6] = v2
    out[..., 1, 8] = np.tanh(v2 * inv_eps)


def regressor(p_known: ArmParams, q, qd, qdd) -> np.ndarray:
    """``Y(q, qd, qdd)`` with ``tau = Y theta`` = :func:`arm2r.dynamics.inverse_dynamics`.

    Only the gravity vector and ``coulomb_eps`` of ``p_known`` are used. Rows (joints):

    ``Y1 = (qdd1, c2 (2 qdd1 + qdd2) - s2 (2 qd1 qd2 + qd2^2), qdd2, gx s1 - gy c1,
    gx s12 - gy c12, qd1, 0, tanh(qd1/eps), 0)``,
    ``Y2 = (0, c2 qdd1 + s2 qd1^2, qdd1 + qdd2, 0, gx s12 - gy c12, 0, qd2, 0,
    tanh(qd2/eps))``.

    Relative angles (rad), rad/s, rad/s^2. Shape ``(2, 9)`` or ``(..., 2, 9)``.
    """
    shape, (q1, q2, v1, v2, u1, u2) = _state(q, qd, qdd)
    y = np.zeros(shape + (2, N_THETA))
    _rest_columns(p_known, q1, q2, v1, v2, y)
    s2, c2 = np.sin(q2), np.cos(q2)
    # d/dt of the momentum columns of momentum_regressor, plus -C^T qd's a2 column
    y[..., 0, 0] = u1
    y[..., 0, 1] = c2 * (2.0 * u1 + u2) - s2 * v2 * (2.0 * v1 + v2)
    y[..., 0, 2] = u2
    y[..., 1, 1] = c2 * u1 + s2 * v1 * v1
    y[..., 1, 2] = u1 + u2
    return y


def momentum_regressor(p_known: ArmParams, q, qd) -> tuple[np.ndarray, np.ndarray]:
    """``(P, R)`` with ``M(q) qd = P theta`` (N m s) and ``-C^T qd + g + f = R theta`` (N m).

    ``tau = d/dt(P theta) + R theta`` is the dynamics without qdd.
    ``P1 = (qd1, c2 (2 qd1 + qd2), qd2, 0, ...)``, ``P2 = (0, c2 qd1, qd1 + qd2, 0, ...)``;
    ``R`` holds the gravity, friction and ``(0, a2 s2 qd1 (qd1 + qd2))`` columns. Shapes
    ``(2, 9)`` or ``(..., 2, 9)``.
    """
    shape, (q1, q2, v1, v2) = _state(q, qd)
    c2 = np.cos(q2)
    mom = np.zeros(shape + (2, N_THETA))
    mom[..., 0, 0] = v1
    mom[..., 0, 1] = c2 * (2.0 * v1 + v2)
    mom[..., 0, 2] = v2
    mom[..., 1, 1] = c2 * v1
    mom[..., 1, 2] = v1 + v2
    rest = np.zeros(shape + (2, N_THETA))
    _rest_columns(p_known, q1, q2, v1, v2, rest)
    return mom, rest


# --------------------------------------------------------------------------- the filter

def _lowpass_coefficients(t: np.ndarray, w: float, held: bool):
    """``(a, beta, gamma)`` of ``x_{k+1} = a x_k + beta u_k + gamma u_{k+1}`` per step."""
    wh = w * np.diff(t)
    a = np.exp(-wh)
    if held:
        return a, 1.0 - a, np.zeros_like(a)
    # beta by its series where w h is small (the closed form cancels)
    beta = np.where(wh > 1e-3, (1.0 - a * (1.0 + wh)) / np.where(wh > 1e-3, wh, 1.0),
                    wh / 2.0 - wh * wh / 3.0 + wh ** 3 / 8.0)
    return a, beta, 1.0 - a - beta


def _lowpass(t: np.ndarray, u: np.ndarray, w: float, held: np.ndarray | None = None,
             x0: np.ndarray | None = None):
    """``L[u]``, ``L = w / (s + w)``, from ``x0`` (default zero) at ``t[0]``; samples along
    axis 0.

    Exact for ``u`` linear between samples: ``x_{k+1} = a x_k + beta u_k + (1 - a - beta)
    u_{k+1}`` with ``a = exp(-w h)``, ``beta = (1 - a (1 + w h)) / (w h)``; columns marked in
    ``held`` are held over each step (``x_{k+1} = a x_k + (1 - a) u_k``).
    """
    a, beta, gamma = _lowpass_coefficients(t, w, False)
    flat = u.reshape(u.shape[0], -1)
    b_now = np.broadcast_to(beta[:, None], (len(a), flat.shape[1])).copy()
    b_next = np.broadcast_to(gamma[:, None], b_now.shape).copy()
    if held is not None:
        mask = np.asarray(held, dtype=bool).reshape(-1)
        b_now[:, mask] = (1.0 - a)[:, None]
        b_next[:, mask] = 0.0
    drive = b_now * flat[:-1] + b_next * flat[1:]
    out = np.empty_like(flat)
    x = np.zeros(flat.shape[1]) if x0 is None else np.asarray(x0, float).reshape(-1)
    out[0] = x
    for k in range(len(a)):
        x = a[k] * x + drive[k]
        out[k + 1] = x
    return out.reshape(u.shape)


def _lowpass_adjoint(t: np.ndarray, v: np.ndarray, w: float, held: bool) -> np.ndarray:
    """``L^T v`` for the discrete :func:`_lowpass` (one kind of column): the same recursion
    backwards in time, ``lam_k = v_k + a_k lam_{k+1}``, ``z_m = beta_m lam_{m+1} +
    gamma_{m-1} lam_m``, so that ``<L u, v> = <u, L^T v>``."""
    a, beta, gamma = _lowpass_coefficients(t, w, held)
    lam = np.zeros_like(v)
    acc = np.zeros(v.shape[1:])
    for k in range(len(v) - 1, 0, -1):
        acc = v[k] + a[k] * acc if k < len(v) - 1 else v[k].copy()
        lam[k] = acc
    z = np.zeros_like(v)
    z[:-1] += beta[:, None] * lam[1:]
    z[1:] += gamma[:, None] * lam[1:]
    return z


def _white_noise_covariance(t, w, effort_hold, yf_w, resid, keep, info):
    """Covariance of theta if each joint's unfiltered equation error is white noise.

    The residual is ``r_j = F e_j`` with ``F = L L`` (the effort's filter), so
    ``cov = info (sum_j s_j^2 B_j^T B_j) info``, ``B_j = F^T (W_j A_j)``, and
    ``s_j^2 = |r_j|^2 / trace(F F^T)``; the trace from four fixed white probes
    (``E |F xi|^2 = trace(F F^T)``).
    """
    n = len(t)
    probes = np.random.default_rng(0).standard_normal((n, 4))
    filtered = _lowpass(t, _lowpass(t, probes, w, np.full(4, effort_hold)), w)[keep]
    trace = float(np.sum(filtered ** 2)) / 4.0
    middle = np.zeros((N_THETA, N_THETA))
    for j in (0, 1):
        v = np.zeros((n, N_THETA))
        v[keep] = yf_w[:, j, :]
        b = _lowpass_adjoint(t, _lowpass_adjoint(t, v, w, False), w, effort_hold)
        middle += float(np.sum(resid[:, j] ** 2)) / trace * (b.T @ b)
    return info @ middle @ info


def _refine(t, q, qd, tau, m: int, effort_hold: bool):
    """The samples with ``m - 1`` states inserted evenly into every interval (``m = 1``: as
    given): ``q`` on the cubic Hermite curve whose slopes are the sampled ``qd`` (the joint
    rates are q's derivative), ``qd`` linear, ``tau`` held or linear as the filter takes it.
    Row ``m k`` is sample ``k``. Shapes ``(m (N - 1) + 1, ...)``."""
    if m == 1:
        return t, q, qd, tau
    s = (np.arange(m) / m)[None, :, None]
    h = np.diff(t)[:, None, None]
    s2, s3 = s * s, s * s * s
    q_fine = ((2.0 * s3 - 3.0 * s2 + 1.0) * q[:-1, None] + (s3 - 2.0 * s2 + s) * h * qd[:-1, None]
              + (3.0 * s2 - 2.0 * s3) * q[1:, None] + (s3 - s2) * h * qd[1:, None])

    def linear(x):
        return x[:-1, None] + s * (x[1:, None] - x[:-1, None])

    tau_fine = np.broadcast_to(tau[:-1, None], q_fine.shape) if effort_hold else linear(tau)
    t_fine = t[:-1, None] + s[..., 0] * h[..., 0]
    return tuple(np.concatenate((x.reshape(-1, *x.shape[2:]), last[-1:]))
                 for x, last in ((t_fine, t), (q_fine, q), (linear(qd), qd), (tau_fine, tau)))


def filtered_regression(p_known: ArmParams, t, q, qd, tau, bandwidth: float,
                        effort_hold: bool = False,
                        substeps: int = SUBSTEPS) -> tuple[np.ndarray, np.ndarray]:
    """``(Yf, tauf)``: both sides of the dynamics filtered by ``F = w^2 / (s + w)^2``.

    ``tauf = F[tau]`` and ``Yf theta = F[dp/dt + R theta] = (w (L - L L)[P - P(t0)]
    + L L R) theta`` (:func:`momentum_regressor`), so ``tauf = Yf theta`` without qdd.
    ``t`` (N,) s increasing, ``q, qd, tau`` (N, 2); ``bandwidth = w`` (rad/s);
    ``effort_hold``: each effort sample is held until the next one (a simulator's step),
    else linear between samples. The filters run on ``substeps`` points per interval
    (:func:`_refine`: the nonlinear columns, e.g. ``cos(q2) qd1``, are evaluated between the
    samples rather than interpolated linearly, which biased the estimate by O(h^2)), in
    chunks of :data:`CHUNK` intervals (bounded memory). Shapes ``(N, 2, 9)`` and ``(N, 2)``.
    """
    if (isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer))
            or not 1 <= substeps <= MAX_SUBSTEPS):
        raise ValueError(f'substeps must be an integer from 1 to {MAX_SUBSTEPS} '
                         f'(got {substeps!r})')
    m = int(substeps)
    n = len(t)
    p0 = momentum_regressor(p_known, q[0], qd[0])[0]
    k = 2 * N_THETA
    held = np.zeros(2 * k + 2, dtype=bool)
    held[-2:] = effort_hold
    once = twice = None
    yf = np.empty((n, 2, N_THETA))
    tf = np.empty((n, 2))
    for start in range(0, max(n - 1, 1), CHUNK):
        stop = min(start + CHUNK, n - 1) + 1
        tc, qc, qdc, tauc = _refine(t[start:stop], q[start:stop], qd[start:stop],
                                    tau[start:stop], m, effort_hold)
        mom, rest = momentum_regressor(p_known, qc, qdc)
        rows = len(tc)
        stacked = np.concatenate(((mom - p0).reshape(rows, -1), rest.reshape(rows, -1), tauc),
                                 axis=1)
        once = _lowpass(tc, stacked, bandwidth, held, None if once is None else once[-1])
        twice = _lowpass(tc, once, bandwidth, None, None if twice is None else twice[-1])
        o, tw = once[::m], twice[::m]
        yf[start:stop] = (bandwidth * (o[:, :k] - tw[:, :k]) + tw[:, k:2 * k]).reshape(
            -1, 2, N_THETA)
        tf[start:stop] = tw[:, 2 * k:]
    return yf, tf

# --------------------------------------------------------------------------- estimation

@dataclass(frozen=True)
class IdentificationResult:
    """The estimate of :func:`identify`.

    ``theta`` and ``standard_errors`` in the order of ``names`` (SI units of the module doc);
    ``condition_number``: of the weighted regressor with unit-norm columns;
    ``residual_rms``: RMS per joint of the filtered torque residual ``tauf - Yf theta`` (N m);
    ``noise_std``: the per-joint noise of the filtered equations the weights came from (N m);
    ``covariance``: of theta (9, 9), whose diagonal's square roots are ``standard_errors``;
    ``samples``: the number of time samples (two equations each) the estimate used;
    ``warnings``: poorly excited parameters and constraints the physical map had to enforce;
    ``arm_params``: the physically consistent :class:`ArmParams` of :func:`physical_parameters`.
    """

    theta: np.ndarray
    standard_errors: np.ndarray
    names: tuple[str, ...]
    condition_number: float
    residual_rms: tuple[float, float]
    noise_std: tuple[float, float]
    covariance: np.ndarray
    warnings: tuple[str, ...]
    arm_params: ArmParams
    samples: int = field(default=0)

    def as_dict(self) -> dict[str, tuple[float, float]]:
        """``{name: (value, standard error)}``."""
        return {n: (float(v), float(s))
                for n, v, s in zip(self.names, self.theta, self.standard_errors, strict=True)}


def _samples(t, q, qd, tau):
    if np.ndim(t) != 1:
        raise ValueError(f't must be a 1-D array of sample times (s) (got shape {np.shape(t)})')
    t = as_batch('t', np.stack((np.asarray(t, dtype=float),) * 2, axis=-1))[:, 0]
    q, qd, tau = (as_batch(name, v) for name, v in (('q', q), ('qd', qd), ('tau', tau)))
    for name, a in (('q', q), ('qd', qd), ('tau', tau)):
        if a.shape != (len(t), 2):
            raise ValueError(f'{name} must have shape (N, 2) = ({len(t)}, 2) like t '
                             f'(got {a.shape})')
    if not np.all(np.diff(t) > 0.0):
        raise ValueError('t must be strictly increasing')
    return t, q, qd, tau


def _not_moving(q, qd, p_known, min_motion):
    """Joints whose position range and speed stay below ``min_motion`` (rad, rad/s)."""
    idle = []
    for j in (0, 1):
        span = float(np.ptp(q[:, j]))
        if span < min_motion and float(np.max(np.abs(qd[:, j]))) < max(
                min_motion, p_known.coulomb_eps):
            idle.append(j + 1)
    return idle


def _weak_directions(a: np.ndarray, threshold: float) -> tuple[float, list[set[str]]]:
    """Condition number of ``a`` with unit-norm columns, and for every singular value below
    ``threshold`` times the largest the names with >= 10 % of that singular vector's weight."""
    norms = np.linalg.norm(a, axis=0)
    zero = norms <= np.finfo(float).tiny
    scaled = a[:, ~zero] / norms[~zero]
    _, s, vt = np.linalg.svd(scaled, full_matrices=False)
    names = [n for n, z in zip(BASE_NAMES, zero, strict=True) if not z]
    weak = [{BASE_NAMES[i] for i in np.flatnonzero(zero)}] if zero.any() else []
    for sv, v in zip(s, vt, strict=True):
        if sv < threshold * s[0]:
            weak.append({names[i] for i in np.flatnonzero(v * v >= 0.1)})
    cond = math.inf if zero.any() or s[-1] == 0.0 else float(s[0] / s[-1])
    return cond, weak


def _newey_west(scores: np.ndarray, lags: int) -> np.ndarray:
    """``sum_l (1 - |l| / (lags + 1)) sum_t g_t g_{t-l}^T`` of per-sample scores (N, k)."""
    s = scores.T @ scores
    for lag in range(1, min(lags, len(scores) - 1) + 1):
        c = scores[lag:].T @ scores[:-lag]
        s += (1.0 - lag / (lags + 1.0)) * (c + c.T)
    return s


def identify(p_known: ArmParams, t, q, qd, tau, *, bandwidth: float = 20.0,
             effort_hold: bool = False, masses: tuple[float, float] | None = None,
             min_motion: float = 0.05, refuse_ratio: float = 1e-7,
             warn_ratio: float = 1e-3, settle: float = 0.0,
             substeps: int = SUBSTEPS) -> IdentificationResult:
    """Estimate theta from sampled joint states and efforts (:func:`filtered_regression`).

    ``p_known`` gives l1, l2, gravity, coulomb_eps and the limits (its masses etc. are
    ignored); ``t`` (N,) s, increasing, any spacing; ``q, qd`` (N, 2) rad, rad/s; ``tau``
    (N, 2) N m, the applied efforts. ``bandwidth`` w (rad/s) of the filter: above the motion's
    frequencies, below the noise. Equations before ``t0 + settle`` are dropped; ``substeps``
    as in :func:`filtered_regression`.

    Weighted least squares with per-joint weights 1 / sigma_j^2 (sigma_j from the ordinary
    least-squares residual, one re-weighting). The filter correlates neighbouring equations,
    so the covariance is ``sigma^2 (A^T W A)^-1`` carried through the filter
    (:func:`_white_noise_covariance`: a white error in the unfiltered equation), each
    parameter's variance raised to the Newey-West sandwich's (15 / (w dt) lags) where that is
    larger (docs/derivation.md, section 8).

    Raises ValueError naming the parameters when a joint does not move (range and speed below
    ``min_motion``: its friction cannot be seen) or the regressor is rank deficient
    (a singular value below ``refuse_ratio`` of the largest, columns scaled to unit norm);
    directions below ``warn_ratio`` are reported in ``warnings``. ``masses = (m1, m2)`` (kg)
    known masses for :func:`physical_parameters`.
    """
    t, q, qd, tau = _samples(t, q, qd, tau)
    w = as_number('bandwidth', bandwidth)
    if not w > 0.0:
        raise ValueError(f'bandwidth must be > 0 rad/s (got {w!r})')
    settle = as_number('settle', settle)
    if len(t) < 4 * N_THETA:
        raise ValueError(f'too few samples to identify {N_THETA} parameters: {len(t)} '
                         f'(need at least {4 * N_THETA})')
    idle = _not_moving(q, qd, p_known, min_motion)
    if idle:
        named = ', '.join(n for j in idle for n in _FRICTION[j])
        raise ValueError(f'the data does not excite {named}: joint '
                         f'{" and ".join(map(str, idle))} does not move (range and speed '
                         f'below {min_motion}); record motion of every joint')
    yf, tf = filtered_regression(p_known, t, q, qd, tau, w, effort_hold, substeps)
    keep = t >= t[0] + settle
    yf, tf = yf[keep], tf[keep]
    a = yf.reshape(-1, N_THETA)
    cond, weak = _weak_directions(a, refuse_ratio)
    if weak:
        named = ', '.join(sorted(set().union(*weak), key=BASE_NAMES.index))
        raise ValueError(f'the data does not excite {named}: the regressor is rank '
                         f'deficient (condition number {cond:.3g}); record motion that '
                         'moves these parameters')
    theta = np.linalg.lstsq(a, tf.reshape(-1), rcond=None)[0]
    sigma = np.sqrt(np.mean((tf - yf @ theta) ** 2, axis=0))
    sigma = np.maximum(sigma, 1e-300 + 1e-12 * np.max(np.abs(tf), axis=0))
    wts = 1.0 / sigma
    aw = (yf * wts[None, :, None]).reshape(-1, N_THETA)
    bw = (tf * wts[None, :]).reshape(-1)
    theta = np.linalg.lstsq(aw, bw, rcond=None)[0]
    resid = tf - yf @ theta
    cond, weak = _weak_directions(aw, warn_ratio)
    info = np.linalg.inv(aw.T @ aw)
    dt_mean = float((t[-1] - t[0]) / (len(t) - 1))
    lags = int(math.ceil(LAG_TIME_CONSTANTS / (w * dt_mean)))
    yf_w = yf * (wts * wts)[None, :, None]
    robust = info @ _newey_west(np.einsum('njk,nj->nk', yf_w, resid), lags) @ info
    cov = _white_noise_covariance(t, w, effort_hold, yf_w, resid, keep, info)
    # the larger of the two per parameter, by scaling (keeps cov positive semi-definite)
    white = np.maximum(np.diag(cov), 1e-300)
    scale = np.sqrt(np.maximum(np.diag(robust) / white, 1.0))
    cov = cov * np.outer(scale, scale)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    warns = [f'poorly excited: {", ".join(sorted(d, key=BASE_NAMES.index))} (condition '
             f'number {cond:.3g})' for d in weak]
    params, phys_warns = physical_parameters(theta, p_known, masses=masses, covariance=cov)
    return IdentificationResult(
        theta=theta, standard_errors=se, names=BASE_NAMES, condition_number=cond,
        residual_rms=tuple(float(x) for x in np.sqrt(np.mean(resid ** 2, axis=0))),
        noise_std=tuple(float(x) for x in sigma), covariance=cov,
        warnings=tuple(warns + phys_warns), arm_params=params, samples=int(len(tf)))


# --------------------------------------------------------------------------- physical map

def _static_moment_2(theta, l1, covariance):
    """m2 r2 (kg m) from a2 / l1 and kg2, weighted by their variances when known."""
    from_a2, kg2 = theta[1] / l1, theta[4]
    if covariance is None:
        return 0.5 * (from_a2 + kg2)
    var_a = covariance[1, 1] / (l1 * l1)
    var_k = covariance[4, 4]
    if not (var_a > 0.0 and var_k > 0.0):
        return 0.5 * (from_a2 + kg2)
    return (from_a2 / var_a + kg2 / var_k) / (1.0 / var_a + 1.0 / var_k)


def _at_least(name: str, value: float, bound: float, scale: float, warns: list[str]) -> float:
    """``max(value, bound)``, with a warning unless it was only rounding (ROUNDING * scale)."""
    if value >= bound:
        return value
    if value < bound - ROUNDING * scale:
        warns.append(f'{name} = {value:.6g} < {bound:.3g} set to {bound:.3g}')
    return bound


def _at_most(name: str, value: float, bound: float, scale: float, warns: list[str],
             why: str = '') -> float:
    """``min(value, bound)``, with a warning unless it was only rounding (ROUNDING * scale)."""
    if value <= bound:
        return value
    if value > bound + ROUNDING * scale:
        warns.append(f'{name} = {value:.6g} > {bound:.6g} set to {bound:.6g}{why}')
    return bound


def physical_parameters(theta, p_known: ArmParams, masses: tuple[float, float] | None = None,
                        covariance=None) -> tuple[ArmParams, list[str]]:
    """A consistent :class:`ArmParams` with (nearly) the base parameters ``theta``.

    M, C and g see the inertial parameters only through ``J1 = I1 + m1 r1^2 + m2 l1^2 =
    a1 - a3``, ``J2 = I2 + m2 r2^2 = a3``, ``k1 = m1 r1 + m2 l1 = kg1`` and ``k2 = m2 r2``
    (``= kg2 = a2 / l1``; both estimates combined by their variances when ``covariance`` is
    given). With ``masses = (m1, m2)`` known: ``r2 = k2 / m2``, ``I2 = J2 - m2 r2^2``,
    ``r1 = (k1 - m2 l1) / m1``, ``I1 = J1 - m1 r1^2 - m2 l1^2``. Without them the masses are
    not identifiable; the ones taken put each centre of mass mid-link when that is consistent
    (``m2 = 2 k2 / l2``, ``m1 = 2 (k1 - m2 l1) / l1``) and are moved to the nearest consistent
    value otherwise. Every bound enforced (``0 <= r_i <= l_i``, ``I_i >= 0``, ``b, fc >= 0``,
    m > 0) is reported in the returned warnings. Lengths, gravity, eps and limits from
    ``p_known``.
    """
    theta = np.asarray(theta, float)
    l1, l2 = p_known.l1, p_known.l2
    warns: list[str] = []
    j2 = float(theta[2])
    j1 = float(theta[0] - theta[2])
    k1 = float(theta[3])
    k2 = float(_static_moment_2(theta, l1, covariance))
    k_scale = abs(k1) + abs(k2)
    j_scale = abs(j1) + abs(j2)
    tiny = ROUNDING * max(j_scale, 1e-300)
    k2 = _at_least('m2 r2', k2, 0.0, k_scale, warns)
    j2 = _at_least('I2 + m2 r2^2 = a3', j2, tiny, j_scale, warns)
    if masses is not None:
        m1 = as_number('masses[0]', masses[0])
        m2 = as_number('masses[1]', masses[1])
        if not (m1 > 0.0 and m2 > 0.0):
            raise ValueError(f'masses must be > 0 kg (got {masses!r})')
    else:
        # consistent m2: r2 <= l2, I2 >= 0 (from below); m1 r1 >= 0, I1 + m1 r1^2 > 0
        # (from above); the mid-link choice kept inside the interval, off its ends
        lo2 = max(k2 / l2, k2 * k2 / j2)
        hi2 = min(k1 / l1, j1 / (l1 * l1))
        m2 = 2.0 * k2 / l2 if k2 > 0.0 else 0.5 * hi2
        if lo2 < hi2:
            margin = 0.05 * (hi2 - lo2)
            m2 = min(max(m2, lo2 + margin), hi2 - margin)
        else:
            m2 = lo2
        if not m2 > 0.0:
            m2 = p_known.m2
        m1 = None
    r2 = _at_most('r2', k2 / m2, l2, l2, warns, f' (m2 r2 = {k2:.6g} needs m2 >= {k2 / l2:.6g})')
    i2 = _at_least('I2', j2 - m2 * r2 * r2, 0.0, j_scale, warns)
    k1r = _at_least('m1 r1 = kg1 - m2 l1', k1 - m2 * l1, 0.0, k_scale, warns)
    j1r = _at_least('I1 + m1 r1^2 = a1 - a3 - m2 l1^2', j1 - m2 * l1 * l1, tiny, j_scale,
                    warns)
    if m1 is None:
        lo1 = max(k1r / l1, k1r * k1r / j1r)
        m1 = max(2.0 * k1r / l1, 1.05 * lo1) if k1r > 0.0 else p_known.m1
    r1 = _at_most('r1', k1r / m1, l1, l1, warns)
    i1 = _at_least('I1', j1r - m1 * r1 * r1, 0.0, j_scale, warns)
    f_scale = float(np.sum(np.abs(theta[5:])))
    friction = {name: _at_least(name, float(value), 0.0, f_scale, warns)
                for name, value in zip(BASE_NAMES[5:], theta[5:], strict=True)}
    params = p_known.with_changes(m1=float(m1), m2=float(m2), r1=float(r1), r2=float(r2),
                                  I1=float(i1), I2=float(i2), **friction)
    return params, warns
