"""Numerically stable log-sum-exp, Boltzmann (softmax) distributions and entropy.

For a temperature ``α > 0``::

    V = α log Σ_z exp(Q_z / α)        (soft maximum; → max Q as α → 0)
    ω_z = exp((Q_z − V) / α)          (Boltzmann; uniform as α → ∞)
    H(ω) = −Σ_z ω_z log ω_z           (nats; 0·log 0 = 0)

``max_ω E_ω[Q] + α H(ω)`` over the simplex is attained at ``ω`` and equals ``V``.
"""

from __future__ import annotations

import numpy as np


def logsumexp(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """``log Σ exp(x)`` along ``axis``, stable for large |x| (−inf entries allowed)."""
    x = np.asarray(x, dtype=float)
    m = np.max(x, axis=axis, keepdims=True)
    m_safe = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):
        out = np.log(np.sum(np.exp(x - m_safe), axis=axis, keepdims=True)) + m_safe
    return np.squeeze(out, axis=axis)


def soft_value(q: np.ndarray, alpha: float, axis: int = -1) -> np.ndarray:
    """``α log Σ exp(q/α)`` along ``axis``."""
    if alpha <= 0:
        raise ValueError(f"alpha must be > 0, got {alpha}")
    return alpha * logsumexp(np.asarray(q, float) / alpha, axis=axis)


def boltzmann(q: np.ndarray, alpha: float, axis: int = -1) -> np.ndarray:
    """``softmax(q/α)`` along ``axis``."""
    if alpha <= 0:
        raise ValueError(f"alpha must be > 0, got {alpha}")
    x = np.asarray(q, float) / alpha
    x = x - np.max(x, axis=axis, keepdims=True)
    e = np.exp(x)
    return e / np.sum(e, axis=axis, keepdims=True)


def entropy(p: np.ndarray, axis: int = -1) -> np.ndarray:
    """Shannon entropy in nats along ``axis`` (``0 log 0 = 0``)."""
    p = np.asarray(p, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(p > 0, p * np.log(np.where(p > 0, p, 1.0)), 0.0)
    return -np.sum(terms, axis=axis)


def total_variation(p: np.ndarray, q: np.ndarray, axis: int = -1) -> np.ndarray:
    """``½ Σ |p − q|`` along ``axis``."""
    return 0.5 * np.sum(np.abs(np.asarray(p, float) - np.asarray(q, float)), axis=axis)
