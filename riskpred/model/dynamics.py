r"""Dynamics integration: control GMMs -> position GMMs (scene frame, metres).

Both models start from the agent's current (unstandardised) position
``pos`` [B, 2] and velocity ``vel`` [B, 2] and take controls per step of
length ``dt`` seconds.

* :class:`SingleIntegrator` (pedestrians): controls are velocities (m/s).
  :math:`p_t = p_0 + dt \sum_{\tau \le t} v_\tau`; covariances add,
  :math:`\Sigma^p_t = \Sigma^p_{t-1} + dt^2 \Sigma^v_t` (no cross terms, as
  the original's Kalman form with a block-diagonal prior).
* :class:`Unicycle` (vehicles): controls are heading rate
  :math:`\omega` (rad/s) and acceleration :math:`a` (m/s^2); state
  :math:`(x, y, \varphi, v)`. The initial heading is the velocity direction
  plus a learned correction :math:`\tanh(W [x_{enc}, \varphi_0] + b)`, the
  initial speed :math:`|v_0|`. For :math:`|\omega| > 0.01` the step is the
  exact constant-turn-rate-and-acceleration solution

  .. math::
      x' = x + \frac{a}{\omega^2}(\cos\varphi' - \cos\varphi) + \frac{v}{\omega}(\sin\varphi' - \sin\varphi)
           + \frac{a}{\omega}\sin\varphi'\,dt, \quad \varphi' = \varphi + \omega dt

      y' = y - \frac{v}{\omega}(\cos\varphi' - \cos\varphi) + \frac{a}{\omega^2}(\sin\varphi' - \sin\varphi)
           - \frac{a}{\omega}\cos\varphi'\,dt, \quad v' = v + a\,dt

  otherwise a straight line :math:`x' = x + (v\,dt + a\,dt^2/2)\cos\varphi`
  (same with sin for y) with the heading kept. Covariances propagate with the
  Jacobians, :math:`\Sigma' = F \Sigma F^T + G \Sigma_u G^T` (EKF), the means
  through the exact step. The released config's control limits (max/min
  acceleration and heading change) are not applied: the eccv2020 code stores
  them without using them.
"""
from __future__ import annotations

import torch
from torch import nn

from .gmm import GMM2D

SMALL_HEADING_RATE = 1e-2  # rad/s: below this the unicycle moves in a straight line


class SingleIntegrator(nn.Module):
    def __init__(self, dt: float, x_size: int = 0) -> None:
        super().__init__()
        self.dt = dt

    def integrate_samples(self, v: torch.Tensor, pos: torch.Tensor, vel: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """Velocity samples [S, B, T, 2] -> positions [S, B, T, 2]."""
        return pos[None, :, None] + torch.cumsum(v, dim=2) * self.dt

    def integrate_distribution(self, v: GMM2D, pos: torch.Tensor, vel: torch.Tensor, x: torch.Tensor) -> GMM2D:
        """Velocity GMM [S, B, T, K] -> position GMM [S, B, T, K]."""
        mus = pos[None, :, None, None] + torch.cumsum(v.mus, dim=2) * self.dt  # [S, B, T, K, 2]
        cov = torch.cumsum(v.covariance(), dim=2) * self.dt**2  # [S, B, T, K, 2, 2]
        return GMM2D.from_covariance(v.log_pis, mus, cov)


def unicycle_step(state: tuple[torch.Tensor, ...], dphi: torch.Tensor, a: torch.Tensor, dt: float):
    """One unicycle step. ``state`` = (x, y, phi, v), all broadcastable with the
    controls ``dphi`` (rad/s) and ``a`` (m/s^2). Returns the new state tuple."""
    x, y, phi, v = state
    small = torch.abs(dphi) <= SMALL_HEADING_RATE
    w = torch.where(small, torch.ones_like(dphi), dphi)  # keeps the exact branch finite where unused
    phi1 = phi + w * dt
    dsin = (torch.sin(phi1) - torch.sin(phi)) / w
    dcos = (torch.cos(phi1) - torch.cos(phi)) / w
    x_exact = x + (a / w) * dcos + v * dsin + (a / w) * torch.sin(phi1) * dt
    y_exact = y - v * dcos + (a / w) * dsin - (a / w) * torch.cos(phi1) * dt
    dist = v * dt + a * dt**2 / 2
    x_line = x + dist * torch.cos(phi)
    y_line = y + dist * torch.sin(phi)
    phi_new = torch.where(small, phi * torch.ones_like(a), phi1)
    return (
        torch.where(small, x_line, x_exact),
        torch.where(small, y_line, y_exact),
        phi_new,
        v + a * dt,
    )


def unicycle_jacobians(state: tuple[torch.Tensor, ...], dphi: torch.Tensor, a: torch.Tensor, dt: float):
    """Jacobians of :func:`unicycle_step`: F = d state'/d state [..., 4, 4] and
    G = d state'/d (dphi, a) [..., 4, 2] (the straight-line branch's below
    the heading-rate threshold, whose heading does not depend on dphi)."""
    _, _, phi, v = state
    phi, v, dphi, a = torch.broadcast_tensors(phi, v, dphi, a)
    small = torch.abs(dphi) <= SMALL_HEADING_RATE
    w = torch.where(small, torch.ones_like(dphi), dphi)
    phi1 = phi + w * dt
    s0, c0, s1, c1 = torch.sin(phi), torch.cos(phi), torch.sin(phi1), torch.cos(phi1)
    dsin = (s1 - s0) / w
    dcos = (c1 - c0) / w
    zero, one = torch.zeros_like(phi), torch.ones_like(phi)

    # exact branch
    f02 = v * dcos - (a / w) * dsin + (a / w) * c1 * dt
    f12 = v * dsin + (a / w) * dcos + (a / w) * s1 * dt
    g00 = (v / w) * c1 * dt - (v / w) * dsin - (2 * a / w**2) * s1 * dt - (2 * a / w**2) * dcos + (a / w) * c1 * dt**2
    g01 = dcos / w + s1 * dt / w
    g10 = (v / w) * dcos - (2 * a / w**2) * dsin + (2 * a / w**2) * c1 * dt + (v / w) * s1 * dt + (a / w) * s1 * dt**2
    g11 = dsin / w - c1 * dt / w
    # straight-line branch
    f02_s = -v * s0 * dt - a * s0 * dt**2 / 2
    f12_s = v * c0 * dt + a * c0 * dt**2 / 2

    f02 = torch.where(small, f02_s, f02)
    f12 = torch.where(small, f12_s, f12)
    f03 = torch.where(small, c0 * dt, dsin)
    f13 = torch.where(small, s0 * dt, -dcos)
    F = torch.stack(
        [
            torch.stack([one, zero, f02, f03], -1),
            torch.stack([zero, one, f12, f13], -1),
            torch.stack([zero, zero, one, zero], -1),
            torch.stack([zero, zero, zero, one], -1),
        ],
        -2,
    )
    g00 = torch.where(small, zero, g00)
    g01 = torch.where(small, c0 * dt**2 / 2, g01)
    g10 = torch.where(small, zero, g10)
    g11 = torch.where(small, s0 * dt**2 / 2, g11)
    g20 = torch.where(small, zero, one * dt)
    G = torch.stack(
        [
            torch.stack([g00, g01], -1),
            torch.stack([g10, g11], -1),
            torch.stack([g20, zero], -1),
            torch.stack([zero, one * dt], -1),
        ],
        -2,
    )
    return F, G


class Unicycle(nn.Module):
    """Unicycle with a learned initial-heading correction
    (``unicycle_initializer``: Linear(x_size + 1, 1))."""

    def __init__(self, dt: float, x_size: int) -> None:
        super().__init__()
        self.dt = dt
        self.unicycle_initializer = nn.Linear(x_size + 1, 1)

    def initial_state(self, pos: torch.Tensor, vel: torch.Tensor, x: torch.Tensor):
        """(x, y, phi, v) each [B]: heading = atan2(vel) + tanh(correction)."""
        phi0 = torch.atan2(vel[:, 1], vel[:, 0])[:, None]  # [B, 1]
        phi0 = phi0 + torch.tanh(self.unicycle_initializer(torch.cat([x, phi0], dim=-1)))
        return pos[:, 0], pos[:, 1], phi0[:, 0], torch.linalg.norm(vel, dim=-1)

    def integrate_samples(self, u: torch.Tensor, pos: torch.Tensor, vel: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """Control samples [S, B, T, 2] (heading rate, acceleration) -> positions [S, B, T, 2]."""
        state = self.initial_state(pos, vel, x)  # each [B], broadcast against [S, B]
        out = []
        for t in range(u.shape[2]):
            state = unicycle_step(state, u[:, :, t, 0], u[:, :, t, 1], self.dt)
            out.append(torch.stack([state[0], state[1]], dim=-1))  # [S, B, 2]
        return torch.stack(out, dim=2)

    def integrate_distribution(self, u: GMM2D, pos: torch.Tensor, vel: torch.Tensor, x: torch.Tensor) -> GMM2D:
        """Control GMM [S, B, T, K] -> position GMM [S, B, T, K] (EKF propagation)."""
        x0, y0, phi0, v0 = self.initial_state(pos, vel, x)
        state = tuple(s[None, :, None] for s in (x0, y0, phi0, v0))  # each [1, B, 1] against [S, B, K]
        cov_u = u.covariance()  # [S, B, T, K, 2, 2]
        S, B, T, K = u.log_pis.shape
        cov = u.mus.new_zeros(S, B, K, 4, 4)
        mus, covs = [], []
        for t in range(T):
            dphi, a = u.mus[:, :, t, :, 0], u.mus[:, :, t, :, 1]  # [S, B, K]
            F, G = unicycle_jacobians(state, dphi, a, self.dt)  # [S, B, K, 4, 4], [S, B, K, 4, 2]
            cov = F @ cov @ F.transpose(-1, -2) + G @ cov_u[:, :, t] @ G.transpose(-1, -2)
            covs.append(cov[..., :2, :2])
            state = unicycle_step(state, dphi, a, self.dt)
            mus.append(torch.stack([state[0], state[1]], dim=-1))  # [S, B, K, 2]
        return GMM2D.from_covariance(u.log_pis, torch.stack(mus, dim=2), torch.stack(covs, dim=2))


def make_dynamics(name: str, dt: float, x_size: int) -> nn.Module:
    if name == "SingleIntegrator":
        return SingleIntegrator(dt, x_size)
    if name == "Unicycle":
        return Unicycle(dt, x_size)
    raise ValueError(f"dynamics: expected 'SingleIntegrator' or 'Unicycle', got {name!r}")
