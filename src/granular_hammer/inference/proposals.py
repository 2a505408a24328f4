"""The proposals of the importance path (:mod:`granular_hammer.inference.importance`):
a multivariate Student-t at the Laplace approximation, or the split one whose signed
scales have heavier tails of their own, each made symmetric under the model's exact
sign flips (:class:`Symmetrised`). Draws and normalised log densities, in NumPy (the
potentials of the draws are the compiled part). Normalised, so that two proposals'
densities compare (``benchmarks/importance_moves.py`` pools two rounds under their
mixture; the package judges each proposal's draws alone)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

NU = 7.0
"""Degrees of freedom of the Student-t proposal."""


def _t_constant(nu: float, dim: int) -> float:
    """The log normalising constant of a standard Student-t in ``dim`` coordinates."""
    return (math.lgamma(0.5 * (nu + dim)) - math.lgamma(0.5 * nu)
            - 0.5 * dim * math.log(nu * math.pi))


def _t_kernel(z, nu=NU):
    """The standard Student-t's log density at whitened coordinates ``z`` (last axis)."""
    d = z.shape[-1]
    return _t_constant(nu, d) - 0.5 * (nu + d) * np.log1p(np.sum(z**2, axis=-1) / nu)


def _student_t_log_density(y, mean, chol_inverse, nu):
    """The Student-t at ``mean`` with scale ``inv(chol_inverse) inv(chol_inverse)^T``."""
    return (_t_kernel((y - mean) @ chol_inverse.T, nu)
            + np.sum(np.log(np.abs(np.diag(chol_inverse)))))


def _t_normals(rng: np.random.Generator, n: int, dim: int, nu=NU) -> np.ndarray:
    """``n`` whitened Student-t draws in ``dim`` coordinates (normals over a shared
    chi)."""
    z = rng.standard_normal((n, dim))
    return z * np.sqrt(nu / rng.chisquare(nu, size=n))[:, None]


class StudentT(NamedTuple):
    """The multivariate Student-t (:data:`NU`) at ``mean`` with scale ``chol chol^T``."""

    mean: np.ndarray
    chol: np.ndarray
    chol_inverse: np.ndarray

    @classmethod
    def of(cls, mean, covariance):
        from granular_hammer.inference.sampling import whitening_factor

        chol = whitening_factor(np.asarray(covariance, dtype=float))
        return cls(np.asarray(mean, dtype=float), chol, np.linalg.inv(chol))

    def draw(self, rng, n: int) -> np.ndarray:
        return self.mean + _t_normals(rng, n, self.mean.size) @ self.chol.T

    def log_density(self, y) -> np.ndarray:
        return _student_t_log_density(y, self.mean, self.chol_inverse, NU)


class Symmetrised(NamedTuple):
    """A proposal ``base`` (``draw(rng, n)``, ``log_density(y)``) made symmetric under
    the sign flips ``flips`` (``(groups, dim)`` +-1): each draw's groups flipped with
    probability 1/2, the density the average of the base's over the ``2^groups``
    flips (normalised where the base's is: a flip preserves volume)."""

    base: object
    flips: np.ndarray

    def draw(self, rng, n: int) -> np.ndarray:
        y = self.base.draw(rng, n)
        if not self.flips.size:
            return y
        chosen = rng.random((n, self.flips.shape[0], 1)) < 0.5
        return y * np.prod(np.where(chosen, self.flips[None], 1.0), axis=1)

    def log_density(self, y) -> np.ndarray:
        if not self.flips.size:
            return self.base.log_density(y)
        combos = np.array([np.prod(np.where(np.array(bits)[:, None], self.flips, 1.0), axis=0)
                           for bits in np.ndindex(*(2,) * self.flips.shape[0])])
        terms = np.stack([self.base.log_density(y * c) for c in combos])
        return np.logaddexp.reduce(terms, axis=0) - math.log(len(combos))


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

    def draw_heavy(self, rng, n: int) -> np.ndarray:
        """``n`` offsets of the scales from the mean, each its own t."""
        return self.heavy_sd * rng.standard_t(NU_SCALE, size=(n, self.heavy.size))

    def heavy_part(self, y):
        """The scales' offsets from the mean in ``y`` and their log density."""
        offset = y[..., self.heavy] - self.mean[self.heavy]
        h = offset / self.heavy_sd
        return offset, (self.heavy.size * _t_constant(NU_SCALE, 1) - np.sum(np.log(self.heavy_sd))
                        - 0.5 * (NU_SCALE + 1.0) * np.sum(np.log1p(h**2 / NU_SCALE), axis=-1))

    def assemble(self, h, rest) -> np.ndarray:
        """Draws from the scales' offsets ``h`` and the rest's values."""
        y = np.empty((h.shape[0], self.mean.size))
        y[:, self.heavy] = self.mean[self.heavy] + h
        y[:, self.rest] = rest
        return y

    def draw(self, rng, n: int) -> np.ndarray:
        h = self.draw_heavy(rng, n)
        return self.assemble(h, self.mean[self.rest] + h @ self.slope.T
                             + _t_normals(rng, n, self.rest.size) @ self.chol.T)

    def log_density(self, y) -> np.ndarray:
        offset, heavy = self.heavy_part(y)
        centre = self.mean[self.rest] + offset @ self.slope.T
        return heavy + _student_t_log_density(y[..., self.rest], centre, self.chol_inverse, NU)


class ConditionalProposal(NamedTuple):
    """:class:`SplitProposal` whose rest follows the signed scales beyond the
    regression: its centre shifted and its covariance changed as the conditional Laplace
    approximation at points along each scale says (:func:`conditional_laplace`),
    piecewise linear between those points, held beyond the last, and summed over the
    scales. A signed scale's spread of the rest
    widens with it (on four clean tubes the Laplace sd of the shared lambda/D and the
    population means 1.3-1.9 times as wide at three scatter sds as at the mode, and
    lambda/D's centre moves by 1.2 of its sd along tau_K_z), which a fixed conditional
    covariance leaves uncovered where most of the posterior lies."""

    split: SplitProposal
    levels: np.ndarray  # (heavy, points) offsets of each scale, in its proposal sd, sorted
    shift: np.ndarray  # (heavy, points, rest): conditional mode minus the regression's centre
    change: np.ndarray  # (heavy, points, rest, rest): the conditional covariance's growth
    growth: np.ndarray  # (heavy, 2, rest, rest): the first and last change

    @classmethod
    def of(cls, split: SplitProposal, levels, shift, change):
        """Each change kept where it widens (its positive part: a sum of changes that
        narrow, along two scales at once, left some covariances indefinite on four
        clean tubes, and a proposal a little too wide only costs draws), and the
        outermost ones again for beyond them."""
        values, vectors = np.linalg.eigh(np.asarray(change, dtype=float))
        change = (vectors * np.maximum(values, 0.0)[..., None, :]) @ np.swapaxes(vectors, -1, -2)
        return cls(split, np.asarray(levels), np.asarray(shift), change, change[:, [0, -1]])

    def _conditional(self, u):
        """Centre offsets and Cholesky factors of the rest's covariance at the scales'
        offsets ``u`` (rows, in proposal sds)."""
        q = self.split
        n, points = u.shape[0], self.levels.shape[1]
        # each row's weight on every scale's points: the two around it (piecewise
        # linear), or beyond the last the last alone, the covariance's change growing
        # as u^2 there (a population mean's conditional variance grows as its spread's
        # square) and the shift held
        weights = np.zeros((n, q.heavy.size, points))
        growth_w = np.zeros((n, q.heavy.size, 2))
        rows = np.arange(n)
        for k in range(q.heavy.size):
            levels = self.levels[k]
            t = np.clip(u[:, k], levels[0], levels[-1])
            right = np.clip(np.searchsorted(levels, t), 1, points - 1)
            a = (t - levels[right - 1]) / (levels[right] - levels[right - 1])
            weights[rows, k, right - 1] = 1.0 - a
            weights[rows, k, right] = a
            side = (u[:, k] > 0).astype(int)
            grow = u[:, k] ** 2 / levels[np.where(side == 1, -1, 0)] ** 2
            growth_w[rows, k, side] = np.maximum(grow - 1.0, 0.0)
        rest = q.rest.size
        shift = weights.reshape(n, -1) @ self.shift.reshape(-1, rest)
        covariance = (np.concatenate([weights.reshape(n, -1), growth_w.reshape(n, -1)], axis=1)
                      @ np.concatenate([self.change.reshape(-1, rest * rest),
                                        self.growth.reshape(-1, rest * rest)])
                      ).reshape(n, rest, rest) + q.chol @ q.chol.T
        return shift, np.linalg.cholesky(covariance)  # the mode's plus growths: definite

    def draw(self, rng, n: int) -> np.ndarray:
        q = self.split
        h = q.draw_heavy(rng, n)
        shift, chol = self._conditional(h / q.heavy_sd)
        z = _t_normals(rng, n, q.rest.size)
        return q.assemble(h, q.mean[q.rest] + h @ q.slope.T + shift
                          + np.einsum("nij,nj->ni", chol, z))

    def log_density(self, y) -> np.ndarray:
        q = self.split
        offset, heavy = q.heavy_part(y)
        shift, chol = self._conditional(offset / q.heavy_sd)
        r = y[..., q.rest] - (q.mean[q.rest] + offset @ q.slope.T + shift)
        z = np.linalg.solve(chol, r[..., None])[..., 0]
        log_det = np.sum(np.log(np.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)
        return heavy + _t_kernel(z) - log_det


CONDITIONAL_LEVELS = (1.0, 2.5, 5.0, 10.0)
"""Offsets of each signed scale (in its proposal sd, each side) at which
:func:`conditional_laplace` takes the rest's conditional Laplace approximation."""
CONDITIONAL_WIDENING = 1.0
"""The scales' own t in :class:`ConditionalProposal`, in the slice's sd
(:func:`~granular_hammer.inference.importance.widened`); 2 gave a lower k-hat on
100,000 draws but fell back to NUTS at one of five seeds."""


def conditional_laplace(pot, problem, mean, covariance, flips, heavy,
                        levels=CONDITIONAL_LEVELS, newton_steps: int = 1):
    """:class:`ConditionalProposal` at the Laplace approximation ``(mean, covariance)``
    (already widened) of the potential ``pot`` on ``problem``, the signed scales at the
    flat coordinates ``heavy``: at each offset of each signed scale (the others at the
    mean, the rest at the regression's centre) one Newton step of the rest towards its
    conditional mode and the inverse of the rest's block of the Hessian there. A scale
    at the mode within a tenth of its sd of 0 (its posterior's mirror point) is taken
    on one side only, the other its mirror image under the scale's sign flip (exact:
    the posterior is symmetric under it)."""
    from granular_hammer.inference.mode import finite_difference_hessian

    mean = np.asarray(mean, dtype=float)
    q = SplitProposal.of(mean, np.asarray(covariance, dtype=float), heavy)
    rest = q.rest
    base = q.chol @ q.chol.T

    def grad(x):
        return np.asarray(pot.value_and_grad(problem, x)[1])

    def at(k, u):
        """The rest's conditional centre minus the regression's, and its conditional
        covariance (``None`` where the Hessian's block is not definite there), at
        scale ``k``'s offset ``u`` (in its sd)."""
        offset = np.zeros(q.heavy.size)
        offset[k] = u * q.heavy_sd[k]
        x = mean.copy()
        x[q.heavy] += offset
        x[rest] += q.slope @ offset
        centre, chol = x[rest].copy(), None
        for step in range(newton_steps + 1):
            block = finite_difference_hessian(grad, x)[np.ix_(rest, rest)]
            try:
                chol = np.linalg.cholesky(block)
            except np.linalg.LinAlgError:
                if step == 0:
                    return np.zeros(rest.size), None
                break  # the last definite step's curvature, at its point
            if step < newton_steps:
                x[rest] -= np.linalg.solve(block, grad(x)[rest])
        inverse = np.linalg.inv(chol)
        return x[rest] - centre, inverse.T @ inverse

    # the changes are taken from the same finite-difference curvature at the mode (the
    # covariance handed in may be floored or moved), else from the regression's
    at_mode = at(0, 0.0)[1] if q.heavy.size else None
    reference = base if at_mode is None else at_mode

    def changed_at(k, u):
        shift, covariance = at(k, u)
        if covariance is None:
            return shift, np.zeros((rest.size, rest.size))
        return shift, covariance - reference

    positive = np.asarray(levels, dtype=float)
    all_levels, shifts, changes = [], [], []
    for k, j in enumerate(q.heavy):
        group = next((f for f in flips if f[j] < 0), None)
        mirror = group is not None and abs(mean[j]) < 0.1 * q.heavy_sd[k]
        right = [changed_at(k, u) for u in positive]
        if mirror:
            signs = group[rest]
            # the mirror point's conditional mode is the flipped one; the regression's
            # centre there is mean - slope u (the mean's flipped coordinates are ~0)
            left = []
            for u, (shift, change) in zip(positive, right, strict=True):
                centre = mean[rest] + q.slope[:, k] * u * q.heavy_sd[k]
                mirrored = signs * (centre + shift)
                left.append((mirrored - (mean[rest] - q.slope[:, k] * u * q.heavy_sd[k]),
                             np.outer(signs, signs) * (change + reference) - reference))
        else:
            left = [changed_at(k, -u) for u in positive]
        points = left[::-1] + [(np.zeros(rest.size), np.zeros((rest.size, rest.size)))] + right
        all_levels.append(np.concatenate([-positive[::-1], [0.0], positive]))
        shifts.append(np.stack([p[0] for p in points]))
        changes.append(np.stack([p[1] for p in points]))
    # the scales' own t CONDITIONAL_WIDENING times the slice's sd, the points where
    # they were
    c = CONDITIONAL_WIDENING
    return ConditionalProposal.of(q._replace(heavy_sd=c * q.heavy_sd),
                                  np.array(all_levels) / c, np.array(shifts), np.array(changes))


__all__ = ["CONDITIONAL_LEVELS", "CONDITIONAL_WIDENING", "NU", "NU_SCALE",
           "ConditionalProposal", "SplitProposal", "StudentT", "Symmetrised",
           "conditional_laplace"]
