"""A posterior without NUTS where a checked proposal will do: importance sampling at the
Laplace approximation, judged by Pareto-smoothed importance sampling (PSIS).

The proposal (:mod:`granular_hammer.inference.proposals`) is a multivariate Student-t
(heavier tails than the posterior's, so that the weights stay bounded) at the
posterior mode, scaled by the inverse Hessian there, in numpyro's unconstrained
coordinates, except along the signed scales (the spreads, the increment scatter),
whose tails are heavier still: each of those has a Student-t of its own and the rest
follow them by the covariance's regression (on three clean four-tube campaigns the
plain t passed on one and fell back to NUTS on two, 100-160 s, the split one passed
on all three in 8-11 s, and on twelve series its k-hat was 0.22-0.24 instead of 0.44).
On confined data the rest's centre and covariance also follow each scale, from the
conditional Laplace approximation at points along it
(:func:`~granular_hammer.inference.proposals.conditional_laplace`):
there the posterior's spread in every other coordinate grows with the scales, and a
fixed conditional covariance left the tubes' sds a few per cent narrow (:data:`CONDITIONAL`).
It is made symmetric under the model's exact sign symmetries (a signed scale and the
coordinates it multiplies change sign together: :func:`sign_flips`), so a posterior
whose signed spreads have two mirror modes is covered by both. Each draw is weighed by the
model's own density (the potential that NUTS would use) over the proposal's, the
weights are smoothed by ArviZ's PSIS, and the result is accepted only when the
Pareto ``k-hat`` is below :data:`PARETO_K_MAX` (:data:`CONFINED_K_MAX` on confined
data) and every judged quantity has an
importance-sampling ESS of at least the target. A round that fails draws more from
the same proposal where only its ESS falls short, or moves the proposal to the weighted
mean and covariance of its own draws (the Laplace curvature underestimates a
hierarchy's spreads), up to :data:`ROUNDS` rounds (:func:`importance_sample`). If no
round passes, the fit falls back to NUTS, started from what the rounds learned, and
says why.

The draws handed on are an importance resample (with replacement, by the smoothed
weights) of the proposals: their means and intervals are the weighted ones up to the
resampling's noise; their R-hat is meaningless and is not reported; the ESS reported
per quantity is the importance sampling's.
"""

from __future__ import annotations

import logging
import math
import time
from typing import NamedTuple

import numpy as np

from granular_hammer.inference import sites
from granular_hammer.inference.potential import Potential, constrained
from granular_hammer.inference.problem import Problem
from granular_hammer.inference.proposals import (
    SplitProposal,
    StudentT,
    Symmetrised,
    conditional_laplace,
)

PARETO_K_MAX = 0.7
"""PSIS is trusted below this ``k-hat`` (Vehtari et al. 2024)."""
CONFINED_K_MAX = 0.5
"""On confined data (a shared lambda/D) a round is accepted only below this k-hat, where
the weights' variance is finite (above 0.5 PSIS still converges, but slowly): on three
clean four-tube data sets at four seeds each, the rounds accepted at k-hat 0.56-0.61
had K_z's sd about 10 % short of NUTS's (0.1277 against 0.1418, 0.1264 against
0.1318), those accepted below 0.5 within 5 % of the nearest NUTS run's
(``benchmarks/importance_k_rule.py``)."""
PROPOSALS = 4000
"""Draws of the proposal in the first round; each later round draws twice as many (a
round costs forward evaluations only: 4000 draws of a 6 x 60 campaign take about 2 s)."""
ROUNDS = 5
"""Rounds (new draws, from the same proposal or a moved one) before falling back to NUTS."""
MAX_PROPOSALS = 32000
"""The most draws of one proposal (about 15-30 s of potentials on a 12 x 100 campaign on
two cores): a round whose ESS would need more moves the proposal instead."""
BUDGET = 40000
"""The most draws of all rounds together: a round that would pass it is not drawn."""
EXTENSION = 2.0
"""More draws of a proposal whose k-hat passes (only the ESS fell short) may take its
draws to this many times :data:`MAX_PROPOSALS`, and all rounds' to this many times
:data:`BUDGET`: those draws are trusted ones, where a move starts afresh. On four clean
tubes (data set 1 of ``regimes.py``) two of four seeds had stopped at the budget after
48,000 draws with k-hat 0.49-0.50 and ESS 173-188, and fell back to NUTS (150-220 s;
``benchmarks/importance_tails.py``, ``importance_k_rule.py``)."""
REFERENCE_BLOWS = 1200
"""The campaign size (blows observed) that :data:`MAX_PROPOSALS` and :data:`BUDGET` are
for: a smaller campaign's draws cost less, and it gets up to :data:`MAX_SCALE` times as
many (:func:`draw_limits`)."""
MAX_SCALE = 4.0
BLOCK = 1000
"""Rows per call of the compiled batch of potentials (padded: one compilation)."""

log = logging.getLogger(__name__)
"""One line per round (INFO): its draws, k-hat and smallest ESS; the widening factors (DEBUG)."""


class ImportanceResult(NamedTuple):
    """One accepted or rejected round (see the module docstring)."""

    x: np.ndarray  # (proposals, dim) unconstrained draws
    weights: np.ndarray  # PSIS-smoothed, normalised to sum 1
    pareto_k: float
    ess: dict  # judged quantity -> importance-sampling ESS
    potential_energy: np.ndarray
    rounds: int
    seconds: float
    accepted: bool
    why: str  # why a round was rejected ("" when accepted)
    mean: np.ndarray  # the weighted mean and covariance of the last round's draws
    covariance: np.ndarray

    @property
    def min_ess(self) -> float:
        return min(self.ess.values()) if self.ess else math.inf


def sign_flips(pot: Potential, problem: Problem) -> np.ndarray:
    """The model's exact sign symmetries as ``(groups, dim)`` +-1 vectors on the flat
    unconstrained coordinates: the increment scatter's and each half-normal law
    parameter's signed site alone; a signed spread together with the coordinates it
    multiplies (classic: ``tau_K_v`` with ``eps_K_v``; data-centred: ``tau_K_v`` with
    ``eps_K[:, 0]`` and ``tau_K_z`` with ``eps_K[:, 1]``)."""
    values = pot.layout.unravel(pot.start(problem))
    groups = []

    def flip(*pieces):
        signs = {k: np.ones(np.shape(v)) for k, v in values.items()}
        for name, index in pieces:
            if name not in signs:
                return
            if index is None:
                signs[name] = -signs[name]
            else:
                signs[name][..., index] = -1.0
        groups.append(pot.layout.ravel(signs))

    flip((sites.SCATTER_SIGNED, None))
    for name in sites.law_parameters():
        flip((sites.signed(name), None))
    if sites.EPS_K in values:
        flip((sites.TAU_K_V_SIGNED, None), (sites.EPS_K, 0))
        flip((sites.TAU_K_Z_SIGNED, None), (sites.EPS_K, 1))
    else:
        flip((sites.TAU_K_V_SIGNED, None), (sites.EPS_K_V, None))
    return np.array([g for g in groups if np.any(g < 0)]).reshape(-1, pot.layout.size)


SLICE_POINTS = 24
"""Points of each side of a scale coordinate's slice (:func:`widened`), geometric from a
quarter of the Laplace sd to :data:`SLICE_REACH` times it."""
SLICE_REACH = 64.0


def scale_coordinates(pot: Potential, problem: Problem) -> list[int]:
    """The flat unconstrained coordinates of the signed scales (sites ending in
    ``_signed``: the spreads, the increment scatter, a half-normal law parameter):
    where the Laplace approximation at the mode is poorest (a spike with long tails)."""
    index = pot.layout.unravel(np.arange(pot.layout.size, dtype=float))
    return [int(j) for name, value in index.items() if name.endswith("_signed")
            for j in np.atleast_1d(np.asarray(value, dtype=int)).ravel()]


def widened(pot: Potential, problem: Problem, mode, covariance) -> np.ndarray:
    """The Laplace covariance widened along each scale coordinate
    (:func:`scale_coordinates`) to the variance of the posterior's slice through the
    mode along it (the potential on :data:`SLICE_POINTS` points a side, interpolated),
    its correlations kept; never narrowed. The curvature at a spread's mode misses
    its tails: on four clean tubes (2026-12-22) the slices of tau_K_v, tau_K_z and the
    increment scatter were 2.5, 3.1 and 1.3 times as wide as the Laplace conditional
    sd; widened so, a first round of 4000 draws had Pareto k-hat 0.69-0.81 instead of
    0.78-0.90 and its weights' ESS 284-446 instead of 49-226 (three seeds)."""
    mode = np.asarray(mode, dtype=float)
    covariance = np.array(covariance, dtype=float)
    coordinates = scale_coordinates(pot, problem)
    if not coordinates:
        return covariance
    # the slice is the posterior given the other coordinates at the mode: compared
    # with the Laplace conditional variance, 1 / H_jj (not its marginal one)
    sds = 1.0 / np.sqrt(np.diag(np.linalg.inv(covariance)))
    side = np.geomspace(0.25, SLICE_REACH, SLICE_POINTS)
    offsets = np.concatenate([-side[::-1], [0.0], side])
    rows = np.repeat(mode[None], len(coordinates) * offsets.size, axis=0)
    for k, j in enumerate(coordinates):
        rows[k * offsets.size:(k + 1) * offsets.size, j] += offsets * sds[j]
    energy = potential_energies(pot, problem, rows).reshape(len(coordinates), offsets.size)
    scale = np.ones(mode.size)
    for k, j in enumerate(coordinates):
        e = energy[k] - np.min(energy[k])
        keep = np.isfinite(e) & (e < 40.0)
        if keep.sum() < 3:
            continue
        t = offsets[keep] * sds[j]
        grid = np.linspace(t.min(), t.max(), 4001)
        density = np.exp(-np.interp(grid, t, e[keep]))
        density /= density.sum()
        if abs(mode[j]) > 2.0 * sds[j]:
            # a mode away from 0 has a mirror image across it (a signed scale's sign is
            # arbitrary): the variance of the mode's own side
            grid = np.sign(mode[j]) * np.abs(mode[j] + grid) - mode[j]
        variance = np.sum(density * (grid - np.sum(density * grid)) ** 2)
        scale[j] = max(1.0, math.sqrt(variance) / sds[j])
    log.debug("  widened: " + ", ".join(f"{j}: {scale[j]:.2f}" for j in coordinates))
    return covariance * np.outer(scale, scale)


CONDITIONAL = True
"""Whether the proposal on confined data (a shared lambda/D) follows the signed scales
(:func:`~granular_hammer.inference.proposals.conditional_laplace`) until a round moves
it, rather than holding the rest's conditional covariance fixed at the mode's. Only
there: on four clean tubes the fixed one was narrow in every sd (K_z's about 7 % short
of long NUTS runs' at each of six seeds, the increment scatter's up to 17.5 %, k-hat
not flagging it); the one that follows was within 10 % at five of the six (at the
sixth, k-hat 0.61, 10-14 % narrow), at about 1.2 s of Hessians and 0.2 s per 4000
draws more. On unbounded data the fixed one agrees with NUTS."""


def draw_limits(problem: Problem, max_proposals: int = MAX_PROPOSALS,
                budget: int = BUDGET) -> tuple[int, int]:
    """``(max_proposals, budget)`` for ``problem``: scaled by :data:`REFERENCE_BLOWS`
    over its observed blows, between 1 and :data:`MAX_SCALE` (a draw's cost is about
    proportional to the blows: four tubes of 100 blows get three times the draws of
    twelve series)."""
    blows = max(int(np.asarray(problem.mask).sum()), 1)
    scale = min(max(REFERENCE_BLOWS / blows, 1.0), MAX_SCALE)
    return int(max_proposals * scale), int(budget * scale)


def potential_energies(pot: Potential, problem: Problem, xs: np.ndarray) -> np.ndarray:
    """The potential (negative log density) of every row of ``xs``, in padded blocks
    (:data:`BLOCK` rows, rounded up to a multiple of the devices that share them)."""
    import jax

    devices = jax.local_device_count()
    size = -(-BLOCK // devices) * devices
    out = []
    for begin in range(0, xs.shape[0], size):
        block = xs[begin:begin + size]
        rows = block.shape[0]
        padded = np.concatenate([block, np.repeat(block[-1:], size - rows, axis=0)])
        out.append(np.asarray(pot.energies(problem, padded))[:rows])
    return np.concatenate(out)


def weighted_ess(values: np.ndarray, weights: np.ndarray) -> float:
    """Importance-sampling ESS of the mean of ``values`` under normalised ``weights``:
    ``var_w(h) / sum w^2 (h - mean_w)^2`` (the variance of a self-normalised estimate
    against that of independent draws; Vehtari et al. 2024, PSIS), at most the weights'
    own ``1 / sum w^2`` (which the first exceeds only where the weight sits on draws
    near the mean: a degenerate sample that must not pass)."""
    kish = 1.0 / np.sum(weights**2)
    mean = np.sum(weights * values)
    centred = values - mean
    variance = np.sum(weights * centred**2)
    spread = np.sum(weights**2 * centred**2)
    if not np.isfinite(variance) or spread <= 0 or variance <= 0:
        return float(kish) if np.ptp(values) == 0 else 0.0
    return float(min(variance / spread, kish))


def weighted_quantiles(values: np.ndarray, weights: np.ndarray, qs) -> np.ndarray:
    """The ``qs`` quantiles of ``values`` under normalised ``weights`` (one sort)."""
    order = np.argsort(values)
    cumulative = np.cumsum(weights[order])
    index = np.minimum(np.searchsorted(cumulative, np.asarray(qs)), values.size - 1)
    return values[order][index]


def judged_ess(pot: Potential, problem: Problem, x: np.ndarray, weights: np.ndarray) -> dict:
    """The ESS of every variable that the verdict judges (population level and each
    experiment's K_v, K_z), from the proposals carrying weight: the smallest of the
    ESS of its mean and of its two 5 % tails (of the indicators below the 5 % and
    above the 95 % weighted quantile), the importance sampling's bulk and tail ESS,
    as NUTS's verdict asks both (ArviZ's ess_bulk, ess_tail)."""
    from granular_hammer.inference.mcmc import judged_draws

    keep = weights > 0
    w = weights[keep]
    values = constrained(pot, problem, x[keep])
    judged = judged_draws(values, 1)
    out = {}
    for name, v in judged.items():
        v = np.asarray(v, dtype=float).reshape(-1)
        low, high = weighted_quantiles(v, w, (0.05, 0.95))
        out[name] = min(weighted_ess(v, w), weighted_ess((v <= low).astype(float), w),
                        weighted_ess((v >= high).astype(float), w))
    return out


def fold(x: np.ndarray, mean: np.ndarray, covariance: np.ndarray, flips: np.ndarray,
         scales) -> np.ndarray:
    """``x`` with each symmetry group of ``flips`` turned to the side of ``mean``'s signed
    scale, where that scale lies more than two proposal sds from 0 (two mirror modes:
    unfolded, they cancel in the weighted mean). A scale whose posterior peaks at 0 is
    one symmetric mode and is left as drawn: folding it at its own sign (or, as until
    2026-12-24, at the group's first coordinate, an ``eps_K`` entry) turns a standard
    normal into a half-normal, and the moved proposal, symmetrised again, into two
    bumps at +-0.8 sd (on four clean tubes the moments so folded put ``eps_K[0]`` at
    -0.96 and +1.00 with sds 0.78-0.82, against 0 and 1.2 for the others)."""
    folded = np.array(x, dtype=float, copy=True)
    scales = set(int(j) for j in scales)
    for flip in flips:
        negative = flip < 0
        # every group of sign_flips holds its signed scale; no other coordinate may lead
        lead = next(int(j) for j in np.flatnonzero(negative) if j in scales)
        if abs(mean[lead]) <= 2.0 * math.sqrt(max(covariance[lead, lead], 0.0)):
            continue
        wrong = np.sign(folded[:, lead]) != np.sign(mean[lead])
        folded[np.ix_(wrong, negative)] *= -1.0
    return folded


def _judge(pot: Potential, problem: Problem, x, log_q, energy, mean, cov, flips,
           ess_target: float, round_: int, start: float,
           k_max: float = PARETO_K_MAX) -> ImportanceResult:
    """One round's verdict on draws ``x`` of the proposal ``(mean, cov)``: PSIS weights,
    k-hat, the judged ESS, and the weighted moments for a next proposal."""
    import arviz as az

    n = x.shape[0]
    log_w = np.where(np.isfinite(energy), -energy - log_q, -np.inf)
    finite = np.isfinite(log_w)
    if finite.sum() < 10:
        why = f"round {round_}: {int((~finite).sum())} of {n} draws invalid"
        return ImportanceResult(x, np.zeros(n), math.inf, {}, energy, round_,
                                time.perf_counter() - start, False, why, mean, cov)
    smoothed, k = az.psislw(np.where(finite, log_w - np.max(log_w[finite]), -np.inf))
    weights = np.exp(smoothed - np.logaddexp.reduce(smoothed[finite]))
    weights = np.where(finite, weights, 0.0)
    k = float(k)
    ess = judged_ess(pot, problem, x, weights)
    worst = min(ess, key=ess.get) if ess else ""
    ok = k < k_max and (not ess or ess[worst] >= ess_target)
    why = "" if ok else (f"round {round_}: Pareto k-hat {k:.2f} (want < {k_max})"
                         f", min ESS {ess.get(worst, 0):.0f} ({worst}; want >= "
                         f"{ess_target:.0f})")
    log.info(f"  importance round {round_}: {n} draws, Pareto k-hat {k:.2f}, min ESS "
             f"{ess.get(worst, 0):.0f} ({worst}), {time.perf_counter() - start:.1f} s")
    # the weighted moments, for the next round (or NUTS's start), shrunk towards the
    # proposal's so that a few heavy draws cannot collapse it
    folded = fold(x, mean, cov, flips, scale_coordinates(pot, problem))
    w_mean = weights @ folded
    centred = folded - w_mean
    w_cov = (centred * weights[:, None]).T @ centred
    share = min(1.0, 1.0 / (1.0 + np.sum(weights**2) * 50.0))
    return ImportanceResult(x, weights, k, ess, energy, round_, time.perf_counter() - start,
                            ok, why, w_mean, share * w_cov + (1.0 - share) * cov)


def importance_sample(pot: Potential, problem: Problem, mode, covariance, seed: int,
                      ess_target: float, proposals: int = PROPOSALS,
                      rounds: int = ROUNDS, max_proposals: int = MAX_PROPOSALS,
                      budget: int = BUDGET) -> ImportanceResult:
    """Rounds of importance sampling from the Laplace approximation ``(mode,
    covariance)`` until one passes (see the module docstring).

    After a round that fails, the next one either draws more from the same proposal
    (where its k-hat passes and its ESS, grown in proportion to the draws, would reach
    the target within :data:`EXTENSION` x ``max_proposals``: the draws of one proposal
    pool into one importance sample) or moves the proposal to the round's weighted
    moments with twice the draws (the draws of earlier proposals are then left out:
    pooled with the moved one's under the two proposals' mixture they raised k-hat on
    four clean tubes, ``benchmarks/importance_moves.py``). The rounds stop early, for
    NUTS, where a moved proposal did worse per draw than the one before it, if that
    one's k-hat passed (on the replica the first round had ESS 155 of 4000 draws at
    k-hat 0.50, the moved ones 21 of 8000 and 43 of 16000, 20 s for nothing), or where
    the next round would take the draws of all rounds past ``budget`` (:data:`EXTENSION`
    x ``budget`` where it draws more of a proposal whose k-hat passes)."""
    start = time.perf_counter()
    max_proposals, budget = draw_limits(problem, max_proposals, budget)
    rng = np.random.default_rng(seed)
    flips = sign_flips(pot, problem)
    mean = np.asarray(mode, dtype=float)
    cov = widened(pot, problem, mean, covariance)

    heavy = scale_coordinates(pot, problem)
    confined = sites.LAMBDA_OVER_D in pot.layout.names
    k_max = CONFINED_K_MAX if confined else PARETO_K_MAX

    def split_t(mean, cov):
        base = SplitProposal.of(mean, cov, heavy) if len(heavy) else StudentT.of(mean, cov)
        return Symmetrised(base, flips)

    def draw(q, n):
        x = q.draw(rng, n)
        return x, q.log_density(x), potential_energies(pot, problem, x)

    if len(heavy) and CONDITIONAL and confined:
        q = Symmetrised(conditional_laplace(pot, problem, mean, cov, flips, heavy), flips)
        # its draws are cheap where it is used (a few short tubes) and its k-hat on 4000
        # was noisy: 0.57-0.78 at four seeds, each of which then moved it (and lost it)
        proposals = int(proposals * draw_limits(problem, 1, 1)[0])
    else:
        q = split_t(mean, cov)
    x, log_q, energy = draw(q, proposals)
    drawn = proposals
    moving, before = False, 0.0  # the last round moved the proposal; ESS per draw before
    for round_ in range(1, rounds + 1):
        result = _judge(pot, problem, x, log_q, energy, mean, cov, flips, ess_target,
                        round_, start, k_max)
        if result.accepted or round_ == rounds or not result.ess:
            return result
        per_draw = result.min_ess / x.shape[0]
        if moving and per_draw < before:
            return result._replace(why=result.why + "; the moved proposal did worse per "
                                   f"draw ({per_draw:.4f} against {before:.4f}): stopped")
        wanted = (math.ceil(1.25 * ess_target / per_draw) if per_draw > 0 else math.inf)
        extend = result.pareto_k < k_max and wanted <= EXTENSION * max_proposals
        # at most three times the draws so far: a small first sample's ESS is noisy
        # (on 12 x 100 with 15 % scatter: 85 of 4000, then 900 of 23431)
        n = (min(wanted, 3 * x.shape[0]) - x.shape[0] if extend
             else proposals * 2 ** round_)
        limit = EXTENSION * budget if extend else budget
        if drawn + n > limit:
            return result._replace(why=result.why + f"; {n} more draws would pass the budget "
                                   f"of {limit:.0f}: stopped")
        drawn += n
        moving = not extend
        if extend:
            more = draw(q, n)  # the same proposal: one importance sample
            x, log_q, energy = (np.concatenate(pair) for pair in zip((x, log_q, energy), more,
                                                                     strict=True))
            continue
        # the ESS of a round whose k-hat failed is no yardstick: its weights are not
        # trusted (four clean tubes, seed 1: 79 of 4000 at k-hat 0.81, then 109 of
        # 8000 at 0.58 after the move, which stopped the rounds here)
        before = per_draw if result.pareto_k < k_max else 0.0
        mean = result.mean
        cov = result.covariance * 1.2  # a little wider than what the draws say
        q = split_t(mean, cov)  # the split one at the draws' moments
        x, log_q, energy = draw(q, n)
    return result


def resample(result: ImportanceResult, chains: int, draws: int, seed: int) -> np.ndarray:
    """Indices of an importance resample, ``(chains, draws)``, with replacement."""
    rng = np.random.default_rng(seed + 7919)
    return rng.choice(result.x.shape[0], size=(chains, draws), p=result.weights)


__all__ = ["BLOCK", "BUDGET", "CONDITIONAL", "CONFINED_K_MAX", "EXTENSION", "MAX_PROPOSALS",
           "MAX_SCALE", "PARETO_K_MAX", "PROPOSALS", "REFERENCE_BLOWS", "ROUNDS",
           "SLICE_POINTS", "SLICE_REACH", "ImportanceResult", "draw_limits", "fold",
           "importance_sample", "judged_ess", "potential_energies", "resample",
           "scale_coordinates", "sign_flips", "weighted_ess", "weighted_quantiles", "widened"]
