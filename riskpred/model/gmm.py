r"""Mixture of bivariate Gaussians over the last dimension (2).

Parameters, with leading batch shape ``[...]`` (typically ``[S, B, T]``):
log mixing weights ``log_pis`` [..., K], means ``mus`` [..., K, 2],
log standard deviations ``log_sigmas`` [..., K, 2], correlations ``corrs``
[..., K] in (-1, 1).

Component density at :math:`x`, with :math:`d = x - \mu`:

.. math::
    \log N_k(x) = -\log 2\pi - \log\sigma_1 - \log\sigma_2 - \tfrac12 \log(1-\rho^2)
        - \frac{1}{2(1-\rho^2)}\Big[\frac{d_1^2}{\sigma_1^2} + \frac{d_2^2}{\sigma_2^2}
        - \frac{2\rho d_1 d_2}{\sigma_1\sigma_2}\Big]

and :math:`\log p(x) = \operatorname{logsumexp}_k(\log\pi_k + \log N_k(x))`,
:math:`\log\pi` normalised. As in Trajectron++, :math:`1-\rho^2` is clamped to
[1e-5, 1] and :math:`\log\pi` below at -1e5. Sampling uses the Cholesky factor
:math:`L = [[\sigma_1, 0], [\rho\sigma_2, \sigma_2\sqrt{1-\rho^2}]]`.

The mode of a single-component mixture is its mean. For several components
Trajectron++ searches a 0.01 grid over the box of the means (a Python loop
per agent and step); :meth:`mode` reaches the same lattice point vectorised:
mean-shift iterations from every component mean and a coarse lattice of
starts (rows that have converged stop iterating), the two best local modes,
then a search of the original's lattice (anchored at the box's lower
corner, densities in float64) within 3 cells of each and within 1 cell of
the three component means whose nearest lattice point is densest (a component sharper than the
grid has a high continuous peak that the lattice misses, so the grid's best
point can lie by another, broader component's mean). With the released
ETH/UCY weights the resulting predictions match the original's agent by
agent (FDE within 0.02 m): eth 100%, zara1 99.87%, zara2 99.98% of agents.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

LOG_2PI = math.log(2 * math.pi)


@dataclass
class GMM2D:
    log_pis: torch.Tensor  # [..., K] normalised
    mus: torch.Tensor  # [..., K, 2]
    log_sigmas: torch.Tensor  # [..., K, 2]
    corrs: torch.Tensor  # [..., K]

    @classmethod
    def from_params(
        cls, log_pis: torch.Tensor, mus: torch.Tensor, log_sigmas: torch.Tensor, corrs: torch.Tensor
    ) -> "GMM2D":
        """Normalise ``log_pis`` (after the original's clamp at -1e5)."""
        log_pis = torch.clamp(log_pis, min=-1e5)
        log_pis = log_pis - torch.logsumexp(log_pis, dim=-1, keepdim=True)
        return cls(log_pis, mus, log_sigmas, corrs)

    @classmethod
    def from_covariance(cls, log_pis: torch.Tensor, mus: torch.Tensor, cov: torch.Tensor) -> "GMM2D":
        """From covariance matrices ``cov`` [..., K, 2, 2] (variances clamped at 1e-8)."""
        var = torch.stack([cov[..., 0, 0].clamp(min=1e-8), cov[..., 1, 1].clamp(min=1e-8)], dim=-1)
        sigmas = torch.sqrt(var)  # [..., K, 2]
        corrs = cov[..., 0, 1] / sigmas.prod(dim=-1)
        return cls.from_params(log_pis, mus, torch.log(sigmas), corrs)

    # ---------------------------------------------------------------- basics
    @property
    def components(self) -> int:
        return self.log_pis.shape[-1]

    @property
    def sigmas(self) -> torch.Tensor:
        return torch.exp(self.log_sigmas)

    @property
    def one_minus_rho2(self) -> torch.Tensor:
        return torch.clamp(1 - self.corrs**2, min=1e-5, max=1)

    def covariance(self) -> torch.Tensor:
        """[..., K, 2, 2]"""
        s = self.sigmas
        c = self.corrs * s.prod(dim=-1)
        row0 = torch.stack([s[..., 0] ** 2, c], dim=-1)
        row1 = torch.stack([c, s[..., 1] ** 2], dim=-1)
        return torch.stack([row0, row1], dim=-2)

    def component_log_prob(self, value: torch.Tensor) -> torch.Tensor:
        """log N_k(value) [..., K] for ``value`` [..., 2] (broadcast over K)."""
        d = value.unsqueeze(-2) - self.mus  # [..., K, 2]
        s = self.sigmas
        omr = self.one_minus_rho2
        quad = ((d / s) ** 2).sum(-1) - 2 * self.corrs * d.prod(-1) / s.prod(-1)  # [..., K]
        return -(2 * LOG_2PI + torch.log(omr) + 2 * self.log_sigmas.sum(-1) + quad / omr) / 2

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        """log p(value) [...] for ``value`` [..., 2] broadcastable to the batch shape."""
        return torch.logsumexp(self.log_pis + self.component_log_prob(value), dim=-1)

    def rsample(self) -> torch.Tensor:
        """One reparameterised sample per batch element [..., 2] (component drawn
        from the mixing weights, not differentiable in the weights)."""
        eps = torch.randn_like(self.mus)  # [..., K, 2]
        s = self.sigmas
        x0 = self.mus[..., 0] + s[..., 0] * eps[..., 0]
        x1 = self.mus[..., 1] + s[..., 1] * (self.corrs * eps[..., 0] + torch.sqrt(self.one_minus_rho2) * eps[..., 1])
        comp = torch.stack([x0, x1], dim=-1)  # [..., K, 2]
        if self.components == 1:
            return comp[..., 0, :]
        idx = torch.distributions.Categorical(logits=self.log_pis).sample()  # [...]
        return torch.gather(comp, -2, idx[..., None, None].expand(*idx.shape, 1, 2)).squeeze(-2)

    # ------------------------------------------------------------------ mode
    def mode(self, resolution: float = 0.01, iterations: int = 30, window: int = 3, keep: int = 5,
             candidates: int = 2, coarse: int = 3, sharp_centers: int = 3, sharp_window: int = 1) -> torch.Tensor:
        """The mode [..., 2]: the mean for one component; otherwise the point of
        the original's grid (step ``resolution`` from the box's lower corner)
        with the highest density among the lattice points within ``window``
        cells of the best ``candidates`` fixed-point modes (so near-ties
        between modes resolve as on the grid) and within ``sharp_window``
        cells of the ``sharp_centers`` component means whose nearest lattice
        point has the highest density (a component sharper than the grid
        puts the grid's best point next to its mean, where mean-shift from
        the broad modes does not look)."""
        if self.components == 1:
            return self.mus[..., 0, :]
        terms = self._flat_terms()
        cand = self._fixed_point_modes(terms, iterations, keep, candidates, coarse)  # [P, C, 2]
        pts, lp = self._grid_refine(terms, cand, resolution, window)  # [P, 2], [P]
        if sharp_centers > 0:
            means = self._best_lattice_means(terms, resolution, sharp_centers)  # [P, M, 2]
            pts_m, lp_m = self._grid_refine(terms, means, resolution, sharp_window)
            pts = torch.where((lp_m > lp)[:, None], pts_m, pts)
        return pts.reshape(*self.mus.shape[:-2], 2)

    def log_prob_candidates(self, x: torch.Tensor) -> torch.Tensor:
        """log p at several points per batch element: ``x`` [..., M, 2] -> [..., M]."""
        terms = self._flat_terms()
        lp = torch.logsumexp(_log_terms(terms, x.reshape(terms.mu.shape[0], -1, 2)), -1)  # [P, M]
        return lp.reshape(x.shape[:-1])

    def _flat_terms(self) -> "_Terms":
        """Per-component constants, batch flattened to P: precision entries and
        log pi_k + log normaliser."""
        K = self.components
        mu = self.mus.reshape(-1, K, 2)  # [P, K, 2]
        s = self.sigmas.reshape(-1, K, 2)
        omr = self.one_minus_rho2.reshape(-1, K)
        rho = self.corrs.reshape(-1, K)
        pa = 1 / (s[..., 0] ** 2 * omr)  # [P, K]
        pd = 1 / (s[..., 1] ** 2 * omr)
        pb = -rho / (s[..., 0] * s[..., 1] * omr)
        logc = (self.log_pis.reshape(-1, K) - LOG_2PI - self.log_sigmas.reshape(-1, K, 2).sum(-1)
                - 0.5 * torch.log(omr))
        return _Terms(mu, pa, pb, pd, logc)

    @staticmethod
    def _fixed_point_modes(terms: "_Terms", iterations: int, keep: int, candidates: int, coarse: int,
                           prune_at: int = 3, tol: float = 1e-5) -> torch.Tensor:
        """Mean-shift for Gaussian mixtures (Carreira-Perpinan 2000) started at
        every component mean and a coarse lattice of the box (a mode's basin
        need not hold a mean): x <- (sum_k r_k P_k)^-1 sum_k r_k P_k mu_k, P_k
        the precisions, r the responsibilities; a monotone ascent to a local
        mode, kept inside the box of the means (the original's search region).
        After ``prune_at`` iterations only the ``keep`` best starts go on.
        Returns the ``candidates`` best local modes [P, C, 2]."""
        mu, pa, pb, pd = terms.mu, terms.pa, terms.pb, terms.pd
        pmu = torch.stack([pa * mu[..., 0] + pb * mu[..., 1], pb * mu[..., 0] + pd * mu[..., 1]], -1)  # [P, K, 2]
        prec = torch.stack([pa, pb, pd], -1)  # [P, K, 3]
        lo, hi = mu.min(dim=1, keepdim=True).values, mu.max(dim=1, keepdim=True).values  # [P, 1, 2]
        f = (torch.arange(coarse, device=mu.device, dtype=mu.dtype) + 0.5) / coarse
        fx, fy = torch.meshgrid(f, f, indexing="ij")
        frac = torch.stack([fx.reshape(-1), fy.reshape(-1)], -1)  # [coarse^2, 2]
        x = torch.cat([mu, lo + frac[None] * (hi - lo)], dim=1)  # [P, M, 2]
        K = mu.shape[1]
        # log pi_k + log N_k(x) as a quadratic form in x - centre, one batched matmul per
        # iteration in float32 (the centring keeps cancellation small; the ascent only needs
        # responsibilities, the lattice search evaluates densities in float64)
        centre = (lo + hi) / 2  # [P, 1, 2]
        mc = mu - centre  # [P, K, 2]
        lin = torch.stack([pa * mc[..., 0] + pb * mc[..., 1], pb * mc[..., 0] + pd * mc[..., 1]], -1)  # [P, K, 2]
        const = terms.logc - 0.5 * (lin * mc).sum(-1)  # [P, K]
        coef = torch.stack([-0.5 * pa, -pb, -0.5 * pd, lin[..., 0], lin[..., 1], const], dim=1)  # [P, 6, K]

        def log_terms(rows: torch.Tensor | None, pts: torch.Tensor) -> torch.Tensor:  # [Pa, M, 2] -> [Pa, M, K]
            c = centre if rows is None else centre[rows]
            xc = pts - c
            feats = torch.stack([xc[..., 0] ** 2, xc[..., 0] * xc[..., 1], xc[..., 1] ** 2, xc[..., 0], xc[..., 1],
                                 torch.ones_like(xc[..., 0])], -1)  # [Pa, M, 6]
            return feats @ (coef if rows is None else coef[rows])

        active = torch.arange(mu.shape[0], device=mu.device)  # rows still moving (all until the prune)
        for it in range(iterations):
            x_a = x if it < prune_at else x[active]
            lw = log_terms(None if it < prune_at else active, x_a)  # [Pa, M, K]
            if it == prune_at and keep < x.shape[1]:
                top = torch.logsumexp(lw, -1).topk(keep, dim=-1).indices  # [P, keep]
                x = x_a = torch.gather(x, 1, top[..., None].expand(-1, -1, 2))
                lw = torch.gather(lw, 1, top[..., None].expand(-1, -1, K))
            r = torch.softmax(lw, dim=-1)  # [Pa, M, K]
            A, B, D = (r @ prec[active]).unbind(-1)  # [Pa, M] each
            bx = r @ pmu[active]  # [Pa, M, 2]
            det = A * D - B * B
            new = torch.stack([(D * bx[..., 0] - B * bx[..., 1]) / det, (A * bx[..., 1] - B * bx[..., 0]) / det], -1)
            new = torch.minimum(torch.maximum(new, lo[active]), hi[active])
            if it < prune_at:
                x = new
                continue
            moving = ((new - x_a).abs() >= tol).flatten(1).any(-1)  # [Pa] converged rows stop
            x[active] = new
            active = active[moving]
            if active.numel() == 0:
                break
        lp = torch.logsumexp(_log_terms(terms, x), -1)  # [P, M]
        top = lp.topk(min(candidates, x.shape[1]), dim=-1).indices  # [P, C]
        return torch.gather(x, 1, top[..., None].expand(-1, -1, 2))

    @staticmethod
    def _lattice(terms: "_Terms", resolution: float) -> tuple[torch.Tensor, torch.Tensor]:
        """Lower corner lo [P, 1, 2] of the box of the means and the last valid
        lattice index [P, 1, 2] (points lo + i * resolution < hi, as
        ``torch.arange(lo, hi, resolution)``; at least the point lo)."""
        lo = terms.mu.min(dim=1, keepdim=True).values  # [P, 1, 2]
        hi = terms.mu.max(dim=1, keepdim=True).values
        return lo, torch.ceil((hi - lo) / resolution).clamp(min=1) - 1

    @staticmethod
    def _best_lattice_means(terms: "_Terms", resolution: float, count: int) -> torch.Tensor:
        """The ``count`` component means [P, M, 2] whose nearest lattice point
        has the highest mixture density."""
        lo, n_max = GMM2D._lattice(terms, resolution)
        near = lo + torch.minimum(torch.round((terms.mu - lo) / resolution).clamp(min=0), n_max) * resolution
        lp = torch.logsumexp(_log_terms(terms, near), -1)  # [P, K]
        top = lp.topk(min(count, lp.shape[1]), dim=-1).indices  # [P, M]
        return torch.gather(terms.mu, 1, top[..., None].expand(-1, -1, 2))

    @staticmethod
    def _grid_refine(terms: "_Terms", centers: torch.Tensor, resolution: float, window: int
                     ) -> tuple[torch.Tensor, torch.Tensor]:
        """Best point [P, 2] and its log density [P] of the lattice
        lo + i * resolution within +-window cells of any of ``centers`` [P, C, 2]."""
        lo, n_max = GMM2D._lattice(terms, resolution)
        i0 = torch.round((centers - lo) / resolution)  # [P, C, 2]
        offs = torch.arange(-window, window + 1, device=centers.device, dtype=centers.dtype)
        idx = torch.minimum((i0[..., None] + offs).clamp(min=0), n_max[..., None])  # [P, C, 2, W]
        px = lo[..., 0, None, None] + idx[..., 0, :, None] * resolution  # [P, C, W, 1]
        py = lo[..., 1, None, None] + idx[..., 1, None, :] * resolution  # [P, C, 1, W]
        pts = torch.stack(torch.broadcast_tensors(px, py), dim=-1).reshape(centers.shape[0], -1, 2)  # [P, C*W*W, 2]
        lp = torch.logsumexp(_quadratic_log_terms(terms, pts, torch.float64), -1).to(pts.dtype)  # [P, C*W*W]
        best = lp.argmax(-1)  # [P] first maximum, as the original's argmax
        best_lp = torch.gather(lp, 1, best[:, None])[:, 0]
        return torch.gather(pts, 1, best[:, None, None].expand(-1, 1, 2))[:, 0], best_lp


@dataclass
class _Terms:
    mu: torch.Tensor  # [P, K, 2]
    pa: torch.Tensor  # [P, K] precision entries [[pa, pb], [pb, pd]]
    pb: torch.Tensor
    pd: torch.Tensor
    logc: torch.Tensor  # [P, K] log pi_k + log normaliser


def _quadratic_log_terms(t: _Terms, x: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """``_log_terms`` as one batched matmul of a quadratic form in x - c (c the
    centre of the box of the means), computed in ``dtype``: [P, M, 2] -> [P, M, K]."""
    mu = t.mu.to(dtype)
    c = (mu.min(dim=1, keepdim=True).values + mu.max(dim=1, keepdim=True).values) / 2  # [P, 1, 2]
    mc = mu - c
    pa, pb, pd = t.pa.to(dtype), t.pb.to(dtype), t.pd.to(dtype)
    lin = torch.stack([pa * mc[..., 0] + pb * mc[..., 1], pb * mc[..., 0] + pd * mc[..., 1]], -1)  # [P, K, 2]
    const = t.logc.to(dtype) - 0.5 * (lin * mc).sum(-1)  # [P, K]
    coef = torch.stack([-0.5 * pa, -pb, -0.5 * pd, lin[..., 0], lin[..., 1], const], dim=1)  # [P, 6, K]
    xc = x.to(dtype) - c
    feats = torch.stack([xc[..., 0] ** 2, xc[..., 0] * xc[..., 1], xc[..., 1] ** 2, xc[..., 0], xc[..., 1],
                         torch.ones_like(xc[..., 0])], -1)  # [P, M, 6]
    return feats @ coef


def _log_terms(t: _Terms, x: torch.Tensor) -> torch.Tensor:
    """log pi_k + log N_k(x) for points ``x`` [P, M, 2] -> [P, M, K]."""
    dx = x[..., 0, None] - t.mu[:, None, :, 0]
    dy = x[..., 1, None] - t.mu[:, None, :, 1]
    quad = t.pa[:, None] * dx * dx + (2 * t.pb[:, None] * dx + t.pd[:, None] * dy) * dy
    return t.logc[:, None] - 0.5 * quad
