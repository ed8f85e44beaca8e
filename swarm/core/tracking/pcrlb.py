"""Posterior Cramer-Rao bound on a moving robot's pose: the filtering bound for tracking.

Tichavsky, Muravchik & Nehorai (1998), "Posterior Cramer-Rao bounds for discrete-time
nonlinear filtering", IEEE Trans. Signal Processing 46(5). For the process
``s_{k+1} = f(s_k, u_k) + w_k``, ``w_k ~ N(0, Q_k)``, and measurements ``z_k`` of ``s_k``, the
mean-square error of *any* unbiased estimator of ``s_k`` from the prior and all data up to
tick ``k`` (odometry and readings; the filtering bound, not the smoothing one) satisfies
``E[(s_hat_k - s_k)(s_hat_k - s_k)^T] >= J_k^-1`` with the recursion

    J_{k+1} = D22 - D21 (J_k + D11)^-1 D12,
    D11 = F^T Q^-1 F,   D12 = D21^T = -F^T Q^-1,   D22 = Q^-1 + J_z,

(:func:`tichavsky_step`). Here the pose is ``s = (x, y, h)`` in the global frame, ``f`` the
unicycle of :mod:`.odometry`, ``Q = G Sigma_u G^T`` the odometry noise mapped to the pose, and
``J_z`` the Fisher information of the tick's mean readings::

    J_z = sum_transmissions sum_j I_d(d_j, K_j) grad(d_j) grad(d_j)^T    (3 x 3),

``I_d`` the model's :meth:`range_information` of a mean of ``K_j`` packets, ``grad(d_j)`` the
gradient of receiver j's distance wrt ``(x, y, h)`` (:func:`.measurement.receiver_ranges`). The
expectations over the state are approximated by their values at the true trajectory (the
common approximation; exact for a linear-Gaussian model).

``Q`` is never invertible for this motion: ``G`` is 3 x 2 (a tick moves the robot along its
heading only), so ``rank Q <= 2``, and ``Q = 0`` for a robot standing still. The equivalent
information form, valid for additive Gaussian process noise with any ``Q >= 0``,

    J_{k+1} = (Q + F J_k^-1 F^T)^-1 + J_z,

is what :func:`trajectory_pcrlb` uses, rewritten so that ``J_k`` need not be invertible
either (a flat prior): with ``F`` invertible (``det F = 1``) and ``Qt = F^-1 Q F^-T``,

    (Q + F J^-1 F^T)^-1 = F^-T J (I + Qt J)^-1 F^-1,

whose inverse ``(I + Qt J)^-1`` always exists (``Qt J`` has eigenvalues >= 0)
(:func:`information_step`). Where ``Q`` is regular both forms are one (the matrix inversion
lemma); the tests check it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from swarm.core.geometry import Layout
from swarm.core.radio import RadioModel
from swarm.core.tracking.measurement import receiver_ranges
from swarm.core.tracking.odometry import OdometryNoise, jacobians

#: An information matrix whose smallest eigenvalue is below this fraction of its largest bounds
#: nothing in some direction: its bound is reported as infinite.
SINGULAR_TOLERANCE = 1e-12

#: One transmission heard in a tick: the transmitter's global ``(x, y)`` (m) and the packets
#: averaged per receiver of the layout (m,).
Heard = tuple[np.ndarray, np.ndarray]


def measurement_information(
    pose: np.ndarray, transmitter_xy: np.ndarray, packets: np.ndarray, layout: Layout, model: RadioModel
) -> np.ndarray:
    """Fisher information ``J_z`` (3 x 3, over ``(x, y, h)``) of the mean readings of one
    transmitter at a robot's receivers (module docstring); a receiver with 0 packets adds none.

    Parameters
    ----------
    pose : numpy.ndarray, shape (3,)
        True ``(x, y, h)``, global frame (m, m, rad).
    transmitter_xy : numpy.ndarray, shape (2,)
        The transmitter's global ``(x, y)``, metres.
    packets : numpy.ndarray, shape (m,)
        Packets averaged per receiver of ``layout``.
    """
    packets = np.asarray(packets)
    distance, gradient = receiver_ranges(pose, layout.positions, np.asarray(transmitter_xy, dtype=float))
    info = np.where(packets > 0, model.range_information(distance, packets), 0.0)
    return (gradient * info[:, None]).T @ gradient


def information_step(information: np.ndarray, f: np.ndarray, q: np.ndarray, measured: np.ndarray) -> np.ndarray:
    """``J_{k+1} = F^-T J (I + Qt J)^-1 F^-1 + J_z`` with ``Qt = F^-1 Q F^-T``: the information
    form ``(Q + F J^-1 F^T)^-1 + J_z`` for any ``Q >= 0`` and any ``J >= 0`` (module docstring).
    ``F`` must be invertible."""
    f_inv = np.linalg.inv(f)
    q_tilde = f_inv @ q @ f_inv.T
    # X = J (I + Qt J)^-1 solves X (I + Qt J) = J, i.e. (I + J Qt) X^T = J: one solve, no inverse.
    x = np.linalg.solve(np.eye(len(f)) + information @ q_tilde, information).T
    out = f_inv.T @ x @ f_inv + measured
    return 0.5 * (out + out.T)


def tichavsky_step(information: np.ndarray, f: np.ndarray, q: np.ndarray, measured: np.ndarray) -> np.ndarray:
    """``J_{k+1} = D22 - D21 (J_k + D11)^-1 D12`` (module docstring); needs a regular ``Q``."""
    q_inv = np.linalg.inv(q)
    d11 = f.T @ q_inv @ f
    d12 = -f.T @ q_inv
    out = q_inv + measured - d12.T @ np.linalg.solve(information + d11, d12)
    return 0.5 * (out + out.T)


def bound_of(information: np.ndarray) -> np.ndarray:
    """``J^-1``, or a matrix of ``inf`` when ``J`` is singular (some direction unbounded)."""
    eig = np.linalg.eigvalsh(information)
    if not eig[-1] > 0.0 or eig[0] <= SINGULAR_TOLERANCE * eig[-1]:
        return np.full(information.shape, np.inf)
    out = np.linalg.inv(information)
    return 0.5 * (out + out.T)


def trajectory_pcrlb(
    poses: np.ndarray,
    increments: np.ndarray,
    heard: Sequence[Sequence[Heard]],
    layout: Layout,
    model: RadioModel,
    noise: OdometryNoise,
    prior_information: np.ndarray,
) -> np.ndarray:
    """The filtering bound at every tick of a true trajectory (module docstring).

    Parameters
    ----------
    poses : numpy.ndarray, shape (T, 3)
        True ``(x, y, h)`` per tick, global frame (m, m, rad).
    increments : numpy.ndarray, shape (T - 1, 2)
        True odometry ``(d, dh)`` from tick k to k + 1 (m, rad); the noise is evaluated at it.
    heard : sequence of T sequences of (transmitter_xy (2,), packets (m,))
        The transmissions each tick's readings come from (possibly none).
    layout : Layout
        The robot's receivers.
    model : RadioModel
        The radio model of the readings.
    noise : OdometryNoise
        The odometry's noise.
    prior_information : numpy.ndarray, shape (3, 3)
        ``J`` of the prior on the pose at tick 0 before its readings: the inverse of the prior
        covariance, or zeros for a flat prior.

    Returns
    -------
    numpy.ndarray, shape (T, 3, 3)
        ``J_k^-1`` per tick: the bound on the covariance of any unbiased estimate of pose k
        from the prior, the odometry up to k and the readings up to and including tick k; ``inf``
        where the information is singular (see :func:`bound_of`).
    """
    poses = np.asarray(poses, dtype=float)
    increments = np.asarray(increments, dtype=float)
    if len(heard) != len(poses) or len(increments) != len(poses) - 1:
        raise ValueError(f"{len(poses)} poses need {len(poses) - 1} increments and {len(poses)} "
                         f"lists of transmissions, got {len(increments)} and {len(heard)}")
    out = np.empty((len(poses), 3, 3))
    information = np.array(prior_information, dtype=float) + _tick_information(poses[0], heard[0], layout, model)
    out[0] = bound_of(information)
    for k in range(1, len(poses)):
        f, g = jacobians(poses[k - 1], increments[k - 1])
        q = g @ noise.increment_covariance(increments[k - 1]) @ g.T
        information = information_step(information, f, q, _tick_information(poses[k], heard[k], layout, model))
        out[k] = bound_of(information)
    return out


def _tick_information(pose: np.ndarray, heard: Sequence[Heard], layout: Layout, model: RadioModel) -> np.ndarray:
    information = np.zeros((3, 3))
    for transmitter_xy, packets in heard:
        information += measurement_information(pose, transmitter_xy, packets, layout, model)
    return information


def position_rms_bound(bound: np.ndarray) -> np.ndarray:
    """``sqrt(trace)`` of the ``(x, y)`` block of each bound (..., 3, 3): the bound on the
    position RMSE, metres (shape ``(...)``)."""
    bound = np.asarray(bound)
    return np.sqrt(bound[..., 0, 0] + bound[..., 1, 1])
