"""Track smoothing and derivatives, vectorised over agents.

Tracks are rows of [A, T] arrays, NaN where the agent is absent; every track
is one contiguous run of frames (agents with gaps are dropped before).
"""
from __future__ import annotations

import numpy as np


def derivative(values: np.ndarray, dt: float, mode: str = "central") -> np.ndarray:
    """d/dt along the last axis of [..., T] tracks, NaN where ``values`` is NaN.

    central: ``np.gradient`` per track (one-sided at both ends), as Trajectron++.
    causal: backward differences, the first step copies the second (no future leak
    except at a track's first frame, which has no past). A one-point track gets 0.
    """
    if mode not in ("central", "causal"):
        raise ValueError(f"derivative mode {mode!r}; expected central or causal")
    valid = ~np.isnan(values)
    fwd = np.full_like(values, np.nan)
    bwd = np.full_like(values, np.nan)
    fwd[..., :-1] = values[..., 1:] - values[..., :-1]
    bwd[..., 1:] = values[..., 1:] - values[..., :-1]
    has_fwd, has_bwd = ~np.isnan(fwd), ~np.isnan(bwd)
    out = np.zeros_like(values)
    if mode == "central":
        both = has_fwd & has_bwd
        out[both] = 0.5 * (fwd[both] + bwd[both])
        only_fwd = has_fwd & ~has_bwd
        out[only_fwd] = fwd[only_fwd]
        only_bwd = has_bwd & ~has_fwd
        out[only_bwd] = bwd[only_bwd]
    else:
        out[has_bwd] = bwd[has_bwd]
        only_fwd = has_fwd & ~has_bwd
        out[only_fwd] = fwd[only_fwd]
    out = out / dt
    out[~valid] = np.nan
    return out


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Angles (rad) to [-pi, pi)."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def continuous_angle(angle: np.ndarray) -> np.ndarray:
    """Unwrap [..., T] headings with Trajectron++'s rule: a step whose ends have
    different signs and lands beyond pi/2 in magnitude is shifted by 2 pi."""
    wrapped = wrap_angle(angle)
    step = np.diff(wrapped, axis=-1)  # [..., T-1]
    flip = (np.sign(wrapped[..., 1:]) != np.sign(wrapped[..., :-1])) & (np.abs(wrapped[..., 1:]) > np.pi / 2)
    step = np.where(flip, step - np.sign(step) * 2.0 * np.pi, step)
    first = np.nan_to_num(wrapped[..., :1])
    out = np.concatenate([first, first + np.nancumsum(step, axis=-1)], axis=-1)
    out[np.isnan(angle)] = np.nan
    # Restart the running sum at each track's first valid frame.
    valid = ~np.isnan(angle)
    start = np.argmax(valid, axis=-1)
    offset = np.take_along_axis(wrapped, start[..., None], -1) - np.take_along_axis(
        np.nan_to_num(out, nan=0.0), start[..., None], -1)
    return out + offset


def angle_derivative(angle: np.ndarray, dt: float, mode: str = "central") -> np.ndarray:
    return derivative(continuous_angle(angle), dt, mode)


def ekf_bicycle_smooth(x: np.ndarray, y: np.ndarray, heading: np.ndarray, speed: np.ndarray,
                       lengths: np.ndarray, dt: float, measurement_noise: float = 1.0
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Extended Kalman filter on a kinematic bicycle state (x, y, heading, speed),
    zero control, run forward over left-aligned tracks [A, L] (valid for the first
    ``lengths[a]`` steps), as Trajectron++'s nuScenes preprocessing.

    The first step is the measurement itself; step i+1 is the update of step i's
    estimate with measurement i+1. Process noise std: 12 dt (position),
    0.5 dt (heading), 6 dt (speed). Returns smoothed (x, y, heading, speed).
    """
    meas = np.stack([x, y, heading, speed], axis=-1).astype(np.float64)  # [A, L, 4]
    num, steps = meas.shape[:2]
    est = meas.copy()
    q = np.diag([(12 * dt) ** 2, (12 * dt) ** 2, (0.5 * dt) ** 2, (6 * dt) ** 2])
    r = np.eye(4) * measurement_noise ** 2
    cov = np.broadcast_to(np.eye(4), (num, 4, 4)).copy()  # [A, 4, 4]
    eye = np.eye(4)
    for i in range(steps - 1):
        active = i < lengths - 1  # [A]
        if not active.any():
            break
        cur = est[:, i]  # [A, 4]
        cos, sin = np.cos(cur[:, 2]), np.sin(cur[:, 2])
        pred = cur.copy()
        pred[:, 0] += dt * cur[:, 3] * cos
        pred[:, 1] += dt * cur[:, 3] * sin
        jac = np.broadcast_to(eye, (num, 4, 4)).copy()  # [A, 4, 4]
        jac[:, 0, 2] = -dt * cur[:, 3] * sin
        jac[:, 0, 3] = dt * cos
        jac[:, 1, 2] = dt * cur[:, 3] * cos
        jac[:, 1, 3] = dt * sin
        cov_pred = jac @ cov @ jac.transpose(0, 2, 1) + q  # [A, 4, 4]
        gain = cov_pred @ np.linalg.inv(cov_pred + r)  # [A, 4, 4]
        innovation = np.nan_to_num(meas[:, i + 1] - pred)  # [A, 4]
        new = pred + np.einsum("aij,aj->ai", gain, innovation)
        new_cov = (eye - gain) @ cov_pred
        est[active, i + 1] = new[active]
        cov[active] = new_cov[active]
    return est[..., 0], est[..., 1], est[..., 2], est[..., 3]


def path_curvature(xy: np.ndarray, lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(curvature, path length) of left-aligned tracks [A, L, 2]; curvature =
    path length / chord - 1. A track whose end returns to its start (chord ~ 0)
    gets (0, 0), as Trajectron++'s trajectory_curvature."""
    steps = np.linalg.norm(np.diff(xy, axis=1), axis=-1)  # [A, L-1]
    valid_step = np.arange(xy.shape[1] - 1)[None, :] < (lengths[:, None] - 1)
    path = np.where(valid_step, steps, 0.0).sum(axis=1)  # [A]
    last = np.take_along_axis(xy, np.maximum(lengths - 1, 0)[:, None, None], axis=1)[:, 0]  # [A, 2]
    chord = np.linalg.norm(last - xy[:, 0], axis=-1)
    degenerate = np.isclose(chord, 0.0)
    curvature = np.where(degenerate, 0.0, path / np.where(degenerate, 1.0, chord) - 1.0)
    return curvature, np.where(degenerate, 0.0, path)


def heading_vector(vx: np.ndarray, vy: np.ndarray, threshold: float = 1.0) -> np.ndarray:
    """Unit velocity direction [..., 2] where speed > ``threshold`` m/s, else 0."""
    v = np.stack([vx, vy], axis=-1)
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, norm, out=np.zeros_like(v), where=norm > threshold)


def _left_align(dense: np.ndarray, first: np.ndarray, length: int) -> np.ndarray:
    """[A, T] -> [A, length] with row a starting at frame first[a] (NaN past the end)."""
    cols = first[:, None] + np.arange(length)[None, :]  # [A, L]
    inside = cols < dense.shape[1]
    out = np.take_along_axis(dense, np.minimum(cols, dense.shape[1] - 1), axis=1)
    return np.where(inside, out, np.nan)


def _scatter_back(dense: np.ndarray, aligned: np.ndarray, agents: np.ndarray, first: np.ndarray) -> None:
    """Inverse of _left_align for the valid (non-NaN) cells of rows ``agents``, in place."""
    rows, cols = np.nonzero(~np.isnan(aligned))
    dense[agents[rows], first[rows] + cols] = aligned[rows, cols]


def track_states(xy: np.ndarray, heading: np.ndarray, first: np.ndarray, last: np.ndarray,
                 is_vehicle: np.ndarray, smooth: np.ndarray, dt: float, mode: str = "central",
                 measurement_noise: float = 1.0, stationary_length: float = 1.0,
                 freeze_to_end: bool = False
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Trajectron++ state construction for contiguous tracks.

    xy [A, T, 2] and heading [A, T] (rad) are raw, NaN outside [first, last].
    Rows with ``smooth`` (non-ego vehicles) go through the bicycle EKF; a smoothed
    track shorter than ``stationary_length`` m is frozen at its first position and
    heading over its own frames, or with ``freeze_to_end`` as the original's
    ``x[0].repeat(T)`` over every frame from its first to T - 1 (the original keeps it
    T frames from its first, past the scene's end: ``frozen_last_frames``).
    Returns state [A, T, 8] float32 (x, y, vx, vy, ax, ay, heading, heading_rate;
    pedestrians have 0 in the last two), stationary [A], curvature [A], track path
    length [A] (m; 0 for unsmoothed rows).
    """
    num, frames = heading.shape
    x, y, psi = xy[..., 0].copy(), xy[..., 1].copy(), heading.copy()
    stationary = np.zeros(num, bool)
    curvature = np.zeros(num)
    path = np.zeros(num)
    rows = np.nonzero(smooth)[0]
    if rows.size:
        lengths = (last - first + 1)[rows]
        span = int(lengths.max())
        f = first[rows]
        ax_, ay_, ah = (_left_align(v[rows], f, span) for v in (x, y, psi))
        speed = np.hypot(derivative(ax_, dt, mode), derivative(ay_, dt, mode))
        sx, sy, sh, _ = ekf_bicycle_smooth(ax_, ay_, ah, speed, lengths, dt, measurement_noise)
        valid = np.arange(span)[None, :] < lengths[:, None]
        sx, sy, sh = (np.where(valid, v, np.nan) for v in (sx, sy, sh))
        curv, pl = path_curvature(np.nan_to_num(np.stack([sx, sy], -1)), lengths)
        still = pl < stationary_length
        for v in (sx, sy, sh):
            v[still] = np.where(valid[still], v[still, :1], np.nan)
        for dense, aligned in ((x, sx), (y, sy), (psi, sh)):
            _scatter_back(dense, aligned, rows, f)
        stationary[rows], curvature[rows], path[rows] = still, curv, pl
        if freeze_to_end:
            frozen = rows[still]
            after = np.arange(frames)[None, :] >= first[frozen, None]  # [S, T]
            for dense in (x, y, psi):
                dense[frozen] = np.where(after, dense[frozen, first[frozen]][:, None], np.nan)
    vx, vy = derivative(x, dt, mode), derivative(y, dt, mode)
    state = np.stack([x, y, vx, vy, derivative(vx, dt, mode), derivative(vy, dt, mode),
                      psi, angle_derivative(psi, dt, mode)], axis=-1)  # [A, T, 8]
    present = ~np.isnan(x)
    state[~is_vehicle, :, 6:] = 0.0
    state[~present] = np.nan
    return state.astype(np.float32), stationary, curvature, path


def frozen_last_frames(first: np.ndarray, last: np.ndarray, stationary: np.ndarray, frames: int) -> np.ndarray:
    """Last frame [A] of each track under the original's freeze: a stationary vehicle
    lasts ``frames`` frames from its first (``x[0].repeat(max_timesteps + 1)``), past
    the scene's end, so that its examples near the end still have a future (it stays
    where it stands); every other track ends at its ``last``."""
    return np.where(stationary, first + frames - 1, last)
