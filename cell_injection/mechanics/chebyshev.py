"""
Chebyshev-Lobatto collocation on [0, 1]: nodes, differentiation, quadrature, interpolation.

A smooth function sampled at the n Chebyshev-Lobatto points is represented by its interpolating
polynomial of degree n - 1; derivatives, integrals and values between the nodes taken from it
converge faster than any power of 1/n for an analytic function (Trefethen, Spectral Methods in
MATLAB, ch. 6 and 12).  Node 0 is t = 0, node n - 1 is t = 1.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np


@lru_cache(maxsize=64)
def nodes(n: int) -> np.ndarray:
    """The n Chebyshev-Lobatto points on [0, 1], increasing."""
    return 0.5 * (1.0 - np.cos(np.pi * np.arange(n) / (n - 1)))


def _barycentric_weights(n):
    w = np.ones(n)
    w[1::2] = -1.0
    w[0] *= 0.5
    w[-1] *= 0.5
    return w


@lru_cache(maxsize=64)
def differentiation_matrix(n: int) -> np.ndarray:
    """D with (D f)(t_i) = f'(t_i) for the interpolant of f on [0, 1]."""
    t = nodes(n)
    w = _barycentric_weights(n)
    dt = t[:, None] - t[None, :]
    np.fill_diagonal(dt, 1.0)
    d = (w[None, :] / w[:, None]) / dt
    np.fill_diagonal(d, 0.0)
    np.fill_diagonal(d, -d.sum(axis=1))        # negative-sum trick: exact for constants
    return d


@lru_cache(maxsize=64)
def quadrature_weights(n: int) -> np.ndarray:
    """Clenshaw-Curtis weights on [0, 1]: sum(q f(t_i)) = integral of the interpolant."""
    m = n - 1
    theta = np.pi * np.arange(n) / m
    q = np.zeros(n)
    v = np.ones(n - 2)
    inner = slice(1, n - 1)
    if m % 2 == 0:
        q[0] = q[-1] = 1.0 / (m * m - 1)
        for k in range(1, m // 2):
            v -= 2.0 * np.cos(2 * k * theta[inner]) / (4 * k * k - 1)
        v -= np.cos(m * theta[inner]) / (m * m - 1)
    else:
        q[0] = q[-1] = 1.0 / (m * m)
        for k in range(1, (m - 1) // 2 + 1):
            v -= 2.0 * np.cos(2 * k * theta[inner]) / (4 * k * k - 1)
    q[inner] = 2.0 * v / m
    return 0.5 * q


@lru_cache(maxsize=64)
def integration_matrix(n: int) -> np.ndarray:
    """
    Q with (Q f)_i = integral from 0 to t_i of the interpolant of f (from its Chebyshev
    coefficients, exactly).
    """
    t = nodes(n)
    m = n - 1
    jk = np.pi * np.outer(np.arange(n), np.arange(n)) / m
    # coefficients c = C f of the interpolant in x = 2 t - 1 = -cos(pi j / m)
    c = (2.0 / m) * np.cos(jk) * ((-1.0) ** np.arange(n))[:, None]
    c[:, 0] *= 0.5
    c[:, -1] *= 0.5
    c[0] *= 0.5
    c[-1] *= 0.5
    theta = np.arccos(np.clip(2.0 * t - 1.0, -1.0, 1.0))
    anti = np.zeros((n, n))               # anti[i, k] = integral from -1 to x_i of T_k
    anti[:, 0] = np.cos(theta) + 1.0
    if n > 1:
        anti[:, 1] = 0.25 * (np.cos(2 * theta) - 1.0)
    for k in range(2, n):
        lo = (-1.0) ** (k + 1) / (2 * (k + 1)) - (-1.0) ** (k - 1) / (2 * (k - 1))
        anti[:, k] = (np.cos((k + 1) * theta) / (2 * (k + 1))
                      - np.cos((k - 1) * theta) / (2 * (k - 1)) - lo)
    return 0.5 * anti @ c                 # dt = dx / 2


@lru_cache(maxsize=256)
def _interpolation_matrix(n: int, key: bytes) -> np.ndarray:
    """M with M f = the interpolant of f (n nodes) at the points packed in ``key``."""
    t = nodes(n)
    w = _barycentric_weights(n)
    tn = np.frombuffer(key, dtype=float)
    diff = tn[:, None] - t[None, :]
    exact = diff == 0.0
    diff[exact] = 1.0
    k = w[None, :] / diff
    m = k / k.sum(-1, keepdims=True)
    hit_rows, hit_cols = np.nonzero(exact)
    m[hit_rows] = 0.0
    m[hit_rows, hit_cols] = 1.0
    m.setflags(write=False)
    return m


def interpolate(values: np.ndarray, t_new) -> np.ndarray:
    """
    Values of the interpolant through ``values`` (last axis: the n nodes) at t_new in [0, 1]
    (barycentric formula, stable; the matrix of each (n, t_new) is kept).
    """
    values = np.asarray(values, float)
    n = values.shape[-1]
    tn = np.ascontiguousarray(np.atleast_1d(np.asarray(t_new, float)))
    return values @ _interpolation_matrix(n, tn.tobytes()).T
