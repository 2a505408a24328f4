"""The proposals of the importance path (:mod:`granular_hammer.inference.importance`):
a multivariate Student-t at the Laplace approximation, or the split one whose signed
scales have heavier tails of their own, each made symmetric under the model's exact
sign flips. Draws and log densities (up to a constant shared by every draw), in
NumPy: the potentials of the draws are the compiled part."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

NU = 7.0
"""Degrees of freedom of the Student-t proposal."""


def _student_t_log_density(y, mean, chol_inverse, nu):
    """Up to a constant shared by every draw and flip."""
    z = (y - mean) @ chol_inverse.T
    return -0.5 * (nu + y.shape[-1]) * np.log1p(np.sum(z**2, axis=-1) / nu)


def proposal(rng: np.random.Generator, mean, covariance, n: int, flips: np.ndarray,
             nu: float = NU):
    """``n`` draws of the sign-symmetrised Student-t and their log densities (up to a
    constant): the t at ``mean`` with scale ``covariance``, each symmetry group flipped
    with probability 1/2, the density the average over the ``2^groups`` flips."""
    from granular_hammer.inference.sampling import whitening_factor

    chol = whitening_factor(np.asarray(covariance))
    chol_inverse = np.linalg.inv(chol)
    z = rng.standard_normal((n, mean.size))
    scale = np.sqrt(nu / rng.chisquare(nu, size=n))
    y = mean + (z * scale[:, None]) @ chol.T
    return _symmetrised(rng, y, flips,
                        lambda v: _student_t_log_density(v, mean, chol_inverse, nu))


def _symmetrised(rng: np.random.Generator, y, flips: np.ndarray, log_density):
    """Draws ``y`` of a density, each symmetry group of ``flips`` flipped with
    probability 1/2, and the log density of the mixture: the average over the
    ``2^groups`` flips."""
    if not flips.size:
        return y, log_density(y)
    n = y.shape[0]
    signs = np.prod(np.where(rng.random((n, flips.shape[0], 1)) < 0.5, flips[None], 1.0),
                    axis=1)
    y = y * signs
    combos = np.array([np.prod(np.where(np.array(bits)[:, None], flips, 1.0), axis=0)
                       for bits in np.ndindex(*(2,) * flips.shape[0])])
    terms = np.stack([log_density(y * c) for c in combos])
    return y, np.logaddexp.reduce(terms, axis=0) - math.log(len(combos))


NU_SCALE = 1.5
"""Degrees of freedom of the scale coordinates' own Student-t in :func:`split_proposal`:
a spread that a few series barely constrain has a posterior tail like |tau|^-(n-1)
(n series) out to its prior's scale, heavier than any Gaussian approximation's;
a t with 1.5 degrees of freedom (tail |tau|^-2.5) stays heavier than that from three
series on."""


class SplitProposal(NamedTuple):
    """The scale coordinates ``heavy`` each their own Student-t (:data:`NU_SCALE`), the
    rest a Student-t (:data:`NU`) conditional on them (the covariance's regression)."""

    mean: np.ndarray
    heavy: np.ndarray  # indices of the scale coordinates
    rest: np.ndarray  # the other indices
    heavy_sd: np.ndarray
    slope: np.ndarray  # (rest, heavy): E[rest | heavy] - mean_rest = slope (heavy - mean)
    chol: np.ndarray  # of the rest's conditional covariance
    chol_inverse: np.ndarray

    @classmethod
    def of(cls, mean, covariance, heavy):
        from granular_hammer.inference.sampling import whitening_factor

        mean = np.asarray(mean, dtype=float)
        heavy = np.asarray(heavy, dtype=int)
        rest = np.setdiff1d(np.arange(mean.size), heavy)
        c_hh = covariance[np.ix_(heavy, heavy)]
        c_rh = covariance[np.ix_(rest, heavy)]
        slope = np.linalg.solve(c_hh, c_rh.T).T
        conditional = covariance[np.ix_(rest, rest)] - slope @ c_rh.T
        chol = whitening_factor(0.5 * (conditional + conditional.T))
        return cls(mean, heavy, rest, np.sqrt(np.diag(c_hh)), slope, chol, np.linalg.inv(chol))

    def draw(self, rng, n: int) -> np.ndarray:
        h = self.heavy_sd * rng.standard_t(NU_SCALE, size=(n, self.heavy.size))
        z = rng.standard_normal((n, self.rest.size))
        scale = np.sqrt(NU / rng.chisquare(NU, size=n))
        y = np.empty((n, self.mean.size))
        y[:, self.heavy] = self.mean[self.heavy] + h
        y[:, self.rest] = (self.mean[self.rest] + h @ self.slope.T
                           + (z * scale[:, None]) @ self.chol.T)
        return y

    def log_density(self, y) -> np.ndarray:
        """Up to a constant shared by every draw and flip."""
        offset = y[..., self.heavy] - self.mean[self.heavy]
        h = offset / self.heavy_sd
        heavy = -0.5 * (NU_SCALE + 1.0) * np.sum(np.log1p(h**2 / NU_SCALE), axis=-1)
        centre = self.mean[self.rest] + offset @ self.slope.T
        rest = _student_t_log_density(y[..., self.rest], centre, self.chol_inverse, NU)
        return heavy + rest


def split_proposal(rng: np.random.Generator, mean, covariance, n: int, flips: np.ndarray,
                   heavy):
    """Like :func:`proposal`, with :class:`SplitProposal` for the unflipped density."""
    q = SplitProposal.of(mean, np.asarray(covariance, dtype=float), heavy)
    return _symmetrised(rng, q.draw(rng, n), flips, q.log_density)


__all__ = ["NU", "NU_SCALE", "SplitProposal", "proposal", "split_proposal"]
