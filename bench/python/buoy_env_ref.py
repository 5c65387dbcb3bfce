"""Independent NumPy reference of the buoy-winch environment (docs/environment.md).

Two codings of the same spec that cross-check each other:

* ``BuoyEnv``      - one environment, written to read like the spec (the oracle);
* ``BuoyEnvBatch`` - n environments stepped at once with vectorised NumPy (the speed baseline).

plus the scripted reference controllers (``greedy_action``, ``mpc_action``) and the tracking
metrics of section 9.  Python 3.11, NumPy only.  Physics in float64; observations and rewards are
returned as float64 (cast to float32 before handing them to learning, as the spec says).

Order of one ``step(action)`` (after step t-1 -> t, t = 1..100):

1. buoy: MPE integration, original ordering: v <- (1-d) v; v <- v + accel*u/m*dt;
   speed clamp; p <- p + v dt; walls (clamp, zero the outward velocity component).
2. robot: env1 fixed; env2 sticky random walk (RNG, below) then the same MPE integration with
   the robot's accel/v_max/box, then the depth walk; path1/path2 kinematic (r_t, h_r(t)).
3. cables: 10 substeps of h = dt/10.  At substep k = 1..10 the pinned end points are placed at
   (1 - k/10) P_t + (k/10) P_{t+1}, then every interior node gets
   a = K (x_{i-1} - 2 x_i + x_{i+1}) [- g_w on the z chain], v <- (v + h a)/(1 + C h),
   x <- x + h v  (drag only implicitly, through the 1/(1 + C h) factor).
4. observation, cable lengths, reward (streak counter) from the post-step state.

RNG scheme (env1/env2 only; path modes draw nothing).  One ``numpy.random.default_rng(seed)`` per
instance, never re-seeded by ``reset``.  ``reset`` draws ``u = rng.random(7)``:
buoy p = -0.9 + 1.8 u[0:2]; robot p = -0.9 + 1.8 u[2:4]; h_r = 0.3 + 0.7 u[4];
robot action a_r = floor(5 u[5]); depth direction delta = floor(3 u[6]) - 1 (env1 draws the same
seven numbers and ignores the last two, so a seed gives the same start in env1 and env2).
Each env2 ``step`` draws ``w = rng.random(4)`` *after* the buoy has moved:
if w[0] < 0.1 then a_r = floor(5 w[1]); if w[2] < 0.1 then delta = floor(3 w[3]) - 1; the robot
then moves with a_r and h_r <- clamp(h_r + 0.01 delta, 0.3, 1.0).  ``BuoyEnvBatch(n, ..., seed)``
owns one generator and draws ``rng.random((n, 7))`` / ``rng.random((n, 4))``, so with n = 1 it
draws exactly what ``BuoyEnv`` with the same seed draws (its physics agree to ~1e-15: the
batched cable update is the same arithmetic regrouped).

ag_b = atan2(v_by, v_bx)/pi reported in (-1, 1]: an exact -1 (v_by = -0.0, v_bx < 0) becomes +1.

Path indexing (the spec's "step t" read as the 1-based step that produces r_t, the same t as e_t):
path1 step t moves 0.02 toward waypoint min(floor(t/10) + 1, 10), snapping if closer than 0.02;
path2 r_t = r(t).  Depth h_r(t) with the same t; r_0, h_r(0) at reset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

MODES = ("env1", "env2", "path1", "path2")

#: Buoy (and env2 robot) action -> unit direction: 0 stay, 1 north, 2 south, 3 east, 4 west.
ACTION_DIRS = np.array([[0.0, 0.0], [0.0, 1.0], [0.0, -1.0], [1.0, 0.0], [-1.0, 0.0]])

PATH1_WAYPOINTS = np.array(
    [
        [0.0, 0.0], [0.3, 0.1], [0.1, 0.4], [-0.3, 0.3], [-0.2, -0.1], [0.2, -0.3],
        [0.4, 0.0], [0.0, 0.2], [-0.4, 0.0], [-0.1, -0.4], [0.0, 0.0],
    ]
)


@dataclass(frozen=True)
class Config:
    """Every constant of environment.md, with the spec's values as defaults."""

    dt: float = 0.1  # s, environment step
    damping: float = 0.25
    mass: float = 1.0
    buoy_accel: float = 2.0
    buoy_vmax: float = 0.5
    buoy_box: float = 1.0  # buoy lives in [-1, 1]^2
    robot_box: float = 0.9  # robot lives in [-0.9, 0.9]^2
    robot_accel: float = 0.5  # env2
    robot_vmax: float = 0.2  # env2
    start_box: float = 0.9  # reset: both p ~ U([-0.9, 0.9]^2)
    depth_min: float = 0.3
    depth_max: float = 1.0
    sticky_p: float = 0.1  # env2: probability of redrawing the robot action per step
    depth_p: float = 0.1  # env2: probability of redrawing delta per step
    depth_step: float = 0.01  # env2: depth change per step, times delta
    winch: tuple = (0.0, -1.0, 0.0)  # point A
    horizon: int = 100  # T, truncation
    path_start_offset: tuple = (0.15, -0.10)  # buoy start relative to r_0 in path modes
    path1_speed: float = 0.02  # per step
    n_ab: int = 20  # surface cable nodes
    n_bc: int = 10  # underwater cable nodes
    k_spring: float = 400.0  # s^-2
    c_drag: float = 4.0  # s^-1
    g_w: float = 0.5  # net submerged weight per unit node mass, z chain only
    substeps: int = 10  # h = dt / substeps = 0.01 s
    hit_radius: float = 0.05  # bonus threshold and the metrics' hit radius
    mu: float = 1.0
    bonus_condition: str = "distance"  # or "speed" (Eq. (3) literally: |v_b| <= 0.05)
    bonus_cap: int | None = None  # None: uncapped (faithful); else mu * min(n, cap)
    rope_coef: float = 0.01
    heading_eps: float = 1e-6  # ag_b = 0 when |v_b| < eps


# ----------------------------------------------------------------------------------------------
# Pieces shared by both codings: the particle update, the paths, the observation.


def integrate_particle(p, v, u, accel, vmax, box, cfg: Config):
    """One MPE step (original ordering) of a particle; works on (2,) or (n, 2) arrays."""
    v = v * (1.0 - cfg.damping)
    v = v + (accel * u / cfg.mass) * cfg.dt
    speed = np.sqrt(np.sum(v * v, axis=-1, keepdims=True))
    v = np.where(speed > vmax, v * (vmax / np.where(speed > 0.0, speed, 1.0)), v)
    p = p + v * cfg.dt
    hi, lo = p > box, p < -box
    p = np.clip(p, -box, box)
    v = np.where((hi & (v > 0.0)) | (lo & (v < 0.0)), 0.0, v)
    return p, v


def path_track(mode: str, cfg: Config = Config()):
    """Robot positions r_t (T+1, 2) and depths h_r(t) (T+1,) for t = 0..T of path1/path2."""
    T = cfg.horizon
    t = np.arange(T + 1, dtype=np.float64)
    if mode == "path1":
        r = np.zeros((T + 1, 2))
        r[0] = PATH1_WAYPOINTS[0]
        for k in range(1, T + 1):
            w = PATH1_WAYPOINTS[min(k // 10 + 1, len(PATH1_WAYPOINTS) - 1)]
            d = w - r[k - 1]
            dist = math.hypot(d[0], d[1])
            r[k] = w if dist < cfg.path1_speed else r[k - 1] + cfg.path1_speed * d / dist
        h = 0.6 + 0.2 * np.sin(2.0 * np.pi * t / 50.0)
    elif mode == "path2":
        ang = 2.0 * np.pi * t / 200.0
        r = np.stack([0.4 * np.cos(ang) - 0.4, 0.4 * np.sin(ang)], axis=1)
        h = 0.6 + 0.1 * np.sin(2.0 * np.pi * t / 100.0)
    else:
        raise ValueError(f"not a path mode: {mode!r}")
    return r, h


def observation(bp, bv, rp, rv, cfg: Config = Config()):
    """Eq. (1): [x_b, y_b, x_r, y_r, D_br, v_bx, v_by, v_rx, v_ry, |v_b|, ag_b]; (.., 11)."""
    d = bp - rp
    dist = np.sqrt(np.sum(d * d, axis=-1))
    speed = np.sqrt(np.sum(bv * bv, axis=-1))
    ag = np.where(speed < cfg.heading_eps, 0.0, np.arctan2(bv[..., 1], bv[..., 0]) / np.pi)
    ag = np.where(ag == -1.0, 1.0, ag)  # the spec reports ag_b in (-1, 1]
    return np.concatenate(
        [bp, rp, dist[..., None], bv, rv, speed[..., None], ag[..., None]], axis=-1
    )


def straight_line(p0, p1, n):
    """n nodes evenly spaced from p0 to p1 (node i = (1 - i/(n-1)) p0 + (i/(n-1)) p1)."""
    s = (np.arange(n, dtype=np.float64) / (n - 1))[:, None]
    return (1.0 - s) * p0 + s * p1


# ----------------------------------------------------------------------------------------------
# The oracle: one environment, coded to follow the spec line by line.


class BuoyEnv:
    """One buoy-winch environment.  ``mode`` in env1, env2, path1, path2."""

    def __init__(self, mode: str = "env1", seed: int = 0, mu: float = 1.0, **overrides):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        self.mode = mode
        self.cfg = replace(Config(), mu=mu, **overrides)
        self.rng = np.random.default_rng(seed)
        self.A = np.array(self.cfg.winch, dtype=np.float64)
        if mode.startswith("path"):
            self._path_r, self._path_h = path_track(mode, self.cfg)
        self.t = None

    # -- state ---------------------------------------------------------------------------------
    def reset(self):
        cfg = self.cfg
        if self.mode.startswith("path"):
            self.rp = self._path_r[0].copy()
            self.h = float(self._path_h[0])
            self.bp = self.rp + np.array(cfg.path_start_offset)
        else:
            u = self.rng.random(7)
            lo, span = -cfg.start_box, 2.0 * cfg.start_box
            self.bp = lo + span * u[0:2]
            self.rp = lo + span * u[2:4]
            self.h = cfg.depth_min + (cfg.depth_max - cfg.depth_min) * u[4]
            self.robot_action = int(5 * u[5])
            self.delta = int(3 * u[6]) - 1
        self.bv = np.zeros(2)
        self.rv = np.zeros(2)
        self.t = 0
        self.streak = 0
        B, C = self._ends()
        self.ab = straight_line(self.A[:2], B[:2], cfg.n_ab)  # (20, 2)
        self.ab_v = np.zeros_like(self.ab)
        self.bc = straight_line(B, C, cfg.n_bc)  # (10, 3)
        self.bc_v = np.zeros_like(self.bc)
        self._lengths()
        return self.obs()

    def _ends(self):
        B = np.array([self.bp[0], self.bp[1], 0.0])
        C = np.array([self.rp[0], self.rp[1], -self.h])
        return B, C

    def obs(self):
        return observation(self.bp, self.bv, self.rp, self.rv, self.cfg)

    def winch_input(self):
        """u_t (12,): s_t followed by h_r."""
        return np.append(self.obs(), self.h)

    # -- dynamics ------------------------------------------------------------------------------
    def step(self, action: int):
        cfg = self.cfg
        if self.t is None:
            raise RuntimeError("call reset() first")
        if self.t >= cfg.horizon:
            raise RuntimeError("episode truncated; call reset()")
        action = int(action)
        if not 0 <= action < 5:
            raise ValueError(f"action must be in 0..4, got {action}")
        B0, C0 = self._ends()

        self.bp, self.bv = integrate_particle(
            self.bp, self.bv, ACTION_DIRS[action], cfg.buoy_accel, cfg.buoy_vmax, cfg.buoy_box, cfg
        )
        t = self.t + 1
        if self.mode == "env2":
            w = self.rng.random(4)
            if w[0] < cfg.sticky_p:
                self.robot_action = int(5 * w[1])
            if w[2] < cfg.depth_p:
                self.delta = int(3 * w[3]) - 1
            self.rp, self.rv = integrate_particle(
                self.rp, self.rv, ACTION_DIRS[self.robot_action],
                cfg.robot_accel, cfg.robot_vmax, cfg.robot_box, cfg,
            )
            self.h = min(max(self.h + cfg.depth_step * self.delta, cfg.depth_min), cfg.depth_max)
        elif self.mode.startswith("path"):
            self.rp = self._path_r[t].copy()
            self.rv = (self._path_r[t] - self._path_r[t - 1]) / cfg.dt
            self.h = float(self._path_h[t])
        B1, C1 = self._ends()
        self._cables(B0, B1, C0, C1)
        self.t = t

        lengths = self._lengths()
        obs = self.obs()
        rewards = self._reward(obs, lengths)
        info = {
            "t": t,
            "buoy_pos": self.bp.copy(), "buoy_vel": self.bv.copy(),
            "robot_pos": self.rp.copy(), "robot_vel": self.rv.copy(), "depth": self.h,
            "l": lengths[:3].copy(), "r_bc_len": float(lengths[3]),
            "winch_tension": cfg.k_spring * float(np.hypot(*(self.ab[1] - self.ab[0]))),
            "u": np.append(obs, self.h), "streak": self.streak,
        }
        return obs, rewards, False, t >= cfg.horizon, info

    def _cables(self, B0, B1, C0, C1):
        """10 substeps of symplectic Euler with implicit drag; end points interpolated."""
        cfg = self.cfg
        n = cfg.substeps
        h = cfg.dt / n
        K, g = cfg.k_spring, cfg.g_w
        denom = 1.0 + cfg.c_drag * h
        ab, abv, bc, bcv = self.ab, self.ab_v, self.bc, self.bc_v
        for k in range(1, n + 1):
            s = k / n
            B = (1.0 - s) * B0 + s * B1
            C = (1.0 - s) * C0 + s * C1
            ab[0] = self.A[:2]
            ab[-1] = B[:2]
            bc[0] = B
            bc[-1] = C
            a = K * (ab[:-2] - 2.0 * ab[1:-1] + ab[2:])
            abv[1:-1] = (abv[1:-1] + h * a) / denom
            ab[1:-1] += h * abv[1:-1]
            a = K * (bc[:-2] - 2.0 * bc[1:-1] + bc[2:])
            a[:, 2] -= g
            bcv[1:-1] = (bcv[1:-1] + h * a) / denom
            bc[1:-1] += h * bcv[1:-1]

    def _lengths(self):
        """[L_AB, L_BC(A), L_BC(L), |R_BC|]."""
        d_ab = np.diff(self.ab, axis=0)
        d_bc = np.diff(self.bc, axis=0)
        L_ab = np.sum(np.sqrt(np.sum(d_ab * d_ab, axis=1)))
        L_bca = np.sum(np.sqrt(np.sum(d_bc[:, :2] * d_bc[:, :2], axis=1)))
        L_bcl = np.sum(np.abs(d_bc[:, 2]))
        R_bc = np.sum(np.sqrt(np.sum(d_bc * d_bc, axis=1)))
        self.lengths = np.array([L_ab, L_bca, L_bcl, R_bc])
        return self.lengths

    def _reward(self, obs, lengths):
        cfg = self.cfg
        r_base = -(abs(obs[0] - obs[2]) + abs(obs[1] - obs[3]))
        gate = obs[4] if cfg.bonus_condition == "distance" else obs[9]
        if gate <= cfg.hit_radius:
            self.streak += 1
            n = self.streak if cfg.bonus_cap is None else min(self.streak, cfg.bonus_cap)
            r_bonus = cfg.mu * n
        else:
            self.streak = 0
            r_bonus = 0.0
        r_rope = -cfg.rope_coef * (lengths[0] + lengths[3])
        return {
            "r_base": float(r_base), "r_bonus": float(r_bonus), "r_rope": float(r_rope),
            "r": float(r_base + r_bonus + r_rope),
        }


# ----------------------------------------------------------------------------------------------
# The speed baseline: n environments in lock step (all truncate together at T).
#
# Cable layout: one float64 array X of shape (68, n), node-major so that every slice over nodes
# is a contiguous block of n values (2x faster than (n, 68) here).  Rows: x of the chain
# A..B..C (AB nodes 0..19, BC nodes 1..9 -> rows 0..28, B shared at row 19), y likewise
# (rows 29..57), z of the BC chain (rows 58..67).  Every junction between the three stacked
# chains is a pinned node, so one second difference over rows 1..66 is exactly the chains'
# Laplacians; a mask zeroes the velocities of the pinned rows so they never move.

_NX = 29  # A..B..C nodes per horizontal component


class BuoyEnvBatch:
    """n environments stepped together with vectorised NumPy.  ``step(actions (n,))``."""

    def __init__(self, n: int, mode: str = "env2", seed: int = 0, mu: float = 1.0,
                 autoreset: bool = False, **overrides):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        self.n, self.mode, self.autoreset = int(n), mode, autoreset
        cfg = self.cfg = replace(Config(), mu=mu, **overrides)
        if cfg.n_ab != 20 or cfg.n_bc != 10:
            raise ValueError("the batched layout is built for n_ab=20, n_bc=10")
        self.rng = np.random.default_rng(seed)
        if mode.startswith("path"):
            self._path_r, self._path_h = path_track(mode, cfg)
        h = cfg.dt / cfg.substeps
        inv = 1.0 / (1.0 + cfg.c_drag * h)
        # Pinned rows 0, 19, 28 (x), 29, 48, 57 (y), 58, 67 (z); inner index = row - 1.
        mask = np.ones(66)
        mask[[18, 27, 28, 47, 56, 57]] = 0.0
        grav = np.zeros(66)
        grav[58:66] = -cfg.g_w  # z interior = rows 59..66
        # The state kept is W = h v (the substep displacement), so that
        # v <- (v + h (K lap + g)) / (1 + C h); x <- x + h v  becomes
        # W <- W c1 + lap c2 + c3; x <- x + W, with the mask folded into c2 and c3 (pinned rows
        # start at W = 0 and so stay there).
        self._c1 = inv
        self._c2 = (mask * (h * h * cfg.k_spring * inv))[:, None]
        self._c3 = (mask * (h * h * inv) * grav)[:, None]
        self._pins = np.array([19, 28, 48, 57, 67])  # moving pins: B_x, C_x, B_y, C_y, C_z
        self.X = np.zeros((68, self.n))
        self.W = np.zeros((66, self.n))  # h * node velocity
        self._lap = np.empty((66, self.n))
        self._tmp = np.empty((66, self.n))
        self.t = None

    def _ends(self):
        """(5, n): B_x, C_x, B_y, C_y, C_z."""
        return np.stack([self.bp[:, 0], self.rp[:, 0], self.bp[:, 1], self.rp[:, 1], -self.h])

    def reset(self):
        cfg, n = self.cfg, self.n
        if self.mode.startswith("path"):
            self.rp = np.broadcast_to(self._path_r[0], (n, 2)).copy()
            self.h = np.full(n, self._path_h[0])
            self.bp = self.rp + np.array(cfg.path_start_offset)
        else:
            u = self.rng.random((n, 7))
            lo, span = -cfg.start_box, 2.0 * cfg.start_box
            self.bp = lo + span * u[:, 0:2]
            self.rp = lo + span * u[:, 2:4]
            self.h = cfg.depth_min + (cfg.depth_max - cfg.depth_min) * u[:, 4]
            self.robot_action = (5 * u[:, 5]).astype(np.int64)
            self.delta = (3 * u[:, 6]).astype(np.int64) - 1
        self.bv = np.zeros((n, 2))
        self.rv = np.zeros((n, 2))
        self.t = 0
        self.streak = np.zeros(n, dtype=np.int64)
        A = np.array(cfg.winch)
        s20 = (np.arange(20) / 19.0)[:, None]
        s10 = (np.arange(10) / 9.0)[:, None]
        X = self.X
        for c, row in ((0, 0), (1, _NX)):
            b, r = self.bp[:, c], self.rp[:, c]
            X[row:row + 20] = (1.0 - s20) * A[c] + s20 * b
            X[row + 19:row + 29] = (1.0 - s10) * b + s10 * r
        X[58:68] = (1.0 - s10) * 0.0 + s10 * (-self.h)
        self.W[:] = 0.0
        self.lengths = self._lengths()
        return self.obs()

    def obs(self):
        return observation(self.bp, self.bv, self.rp, self.rv, self.cfg)

    def step(self, actions):
        cfg, n = self.cfg, self.n
        if self.t is None:
            raise RuntimeError("call reset() first")
        if self.t >= cfg.horizon:
            raise RuntimeError("episode truncated; call reset()")
        actions = np.asarray(actions)
        if actions.shape != (n,) or actions.min() < 0 or actions.max() > 4:
            raise ValueError(f"actions must be shape ({n},) with values in 0..4")
        E0 = self._ends()
        self.bp, self.bv = integrate_particle(
            self.bp, self.bv, ACTION_DIRS[actions], cfg.buoy_accel, cfg.buoy_vmax, cfg.buoy_box, cfg
        )
        t = self.t + 1
        if self.mode == "env2":
            w = self.rng.random((n, 4))
            redraw = w[:, 0] < cfg.sticky_p
            self.robot_action = np.where(redraw, (5 * w[:, 1]).astype(np.int64), self.robot_action)
            redraw = w[:, 2] < cfg.depth_p
            self.delta = np.where(redraw, (3 * w[:, 3]).astype(np.int64) - 1, self.delta)
            self.rp, self.rv = integrate_particle(
                self.rp, self.rv, ACTION_DIRS[self.robot_action],
                cfg.robot_accel, cfg.robot_vmax, cfg.robot_box, cfg,
            )
            self.h = np.clip(self.h + cfg.depth_step * self.delta, cfg.depth_min, cfg.depth_max)
        elif self.mode.startswith("path"):
            self.rp = np.broadcast_to(self._path_r[t], (n, 2)).copy()
            self.rv = np.broadcast_to((self._path_r[t] - self._path_r[t - 1]) / cfg.dt, (n, 2)).copy()
            self.h = np.full(n, self._path_h[t])
        E1 = self._ends()
        self._cables(E0, E1)
        self.t = t

        lengths = self.lengths = self._lengths()
        obs = self.obs()
        d = self.bp - self.rp
        r_base = -(np.abs(d[:, 0]) + np.abs(d[:, 1]))
        gate = obs[:, 4] if cfg.bonus_condition == "distance" else obs[:, 9]
        hit = gate <= cfg.hit_radius
        self.streak = np.where(hit, self.streak + 1, 0)
        capped = self.streak if cfg.bonus_cap is None else np.minimum(self.streak, cfg.bonus_cap)
        r_bonus = cfg.mu * capped
        r_rope = -cfg.rope_coef * (lengths[:, 0] + lengths[:, 3])
        rewards = {"r_base": r_base, "r_bonus": r_bonus, "r_rope": r_rope,
                   "r": r_base + r_bonus + r_rope}
        truncated = t >= cfg.horizon
        info = {"t": t, "depth": self.h, "l": lengths[:, :3], "r_bc_len": lengths[:, 3]}
        if truncated and self.autoreset:
            info["final_obs"] = obs
            obs = self.reset()
        return obs, rewards, np.zeros(n, dtype=bool), np.full(n, truncated), info

    def _cables(self, E0, E1):
        X, W, lap, tmp = self.X, self.W, self._lap, self._tmp
        c1, c2, c3, pins = self._c1, self._c2, self._c3, self._pins
        inner, left, right = X[1:-1], X[:-2], X[2:]
        dE = E1 - E0
        ns = self.cfg.substeps
        for k in range(1, ns + 1):
            X[pins] = E0 + (k / ns) * dE if k < ns else E1
            np.add(left, right, out=lap)
            np.multiply(inner, 2.0, out=tmp)
            lap -= tmp
            lap *= c2
            W *= c1
            W += lap
            W += c3
            inner += W

    def _lengths(self):
        """(n, 4): [L_AB, L_BC(A), L_BC(L), |R_BC|]."""
        X = self.X
        dx = np.diff(X[0:_NX], axis=0)  # (28, n): AB segments 0..18, BC 19..27
        dy = np.diff(X[_NX:2 * _NX], axis=0)
        dz = np.diff(X[58:68], axis=0)  # (9, n)
        hxy2 = dx * dx + dy * dy
        hxy = np.sqrt(hxy2)
        out = np.empty((self.n, 4))
        out[:, 0] = hxy[:19].sum(0)
        out[:, 1] = hxy[19:].sum(0)
        out[:, 2] = np.abs(dz).sum(0)
        out[:, 3] = np.sqrt(hxy2[19:] + dz * dz).sum(0)
        return out


# ----------------------------------------------------------------------------------------------
# Scripted reference controllers.  Both see only the 11-value observation: buoy p, v and robot
# p, v; they know the buoy's dynamics exactly and predict the robot at constant velocity.


def _buoy_predict(p, v, u, cfg: Config):
    return integrate_particle(p, v, u, cfg.buoy_accel, cfg.buoy_vmax, cfg.buoy_box, cfg)


def greedy_action(obs, cfg: Config = Config()):
    """Coast-predicting bang-bang.

    For each action a: one step with a, then coasting with action 0 until rest, whose stopping
    point is p_1 + v_1 dt (1-d)/d in closed form (walls ignored while coasting).  The robot is
    predicted at constant velocity over the same 0.4 s (one step plus the coast's dt (1-d)/d),
    so a buoy that already moves with the robot sees zero predicted error.  The action whose
    stopping point is nearest the robot's predicted point wins; ties go to the lowest index.
    """
    obs = np.asarray(obs, dtype=np.float64)
    bp, bv, rp, rv = obs[0:2], obs[5:7], obs[2:4], obs[7:9]
    p1, v1 = _buoy_predict(bp[None, :], bv[None, :], ACTION_DIRS, cfg)
    coast = cfg.dt * (1.0 - cfg.damping) / cfg.damping
    rest = p1 + v1 * coast
    target = rp + rv * (cfg.dt + coast)
    d = rest - target
    return int(np.argmin(np.sum(d * d, axis=1)))


def mpc_action(obs, cfg: Config = Config(), horizon: int = 8):
    """Exhaustive 8-step search MPC (all 5^8 = 390,625 action sequences, no pruning).

    The tree is expanded level by level (5 + 25 + ... + 5^8 nodes) by broadcasting each node's
    buoy state against the 5 actions; every node carries its accumulated cost.  The buoy model
    is the environment's own (damping, accel, speed clamp, walls).  Cost of a sequence = sum
    over k = 1..8 of the Euclidean distance between the predicted buoy and the robot
    extrapolated at constant velocity, r + k dt v_r.  The first action of the cheapest sequence
    is applied (receding horizon); ties go to the lexicographically lowest sequence.
    """
    obs = np.asarray(obs, dtype=np.float64)
    keep = 1.0 - cfg.damping
    push = (cfg.buoy_accel / cfg.mass) * cfg.dt
    ux, uy = push * ACTION_DIRS[:, 0], push * ACTION_DIRS[:, 1]
    vmax, box, dt = cfg.buoy_vmax, cfg.buoy_box, cfg.dt
    px, py, vx, vy = (np.array([obs[i]]) for i in (0, 1, 5, 6))
    rx, ry, rvx, rvy = obs[2], obs[3], obs[7], obs[8]
    cost = np.zeros(1)
    for k in range(1, horizon + 1):
        # children of every node, row-major: node j, action a -> j * 5 + a
        vx = (keep * vx[:, None] + ux).ravel()
        vy = (keep * vy[:, None] + uy).ravel()
        speed = np.sqrt(vx * vx + vy * vy)
        over = speed > vmax
        if over.any():
            scale = np.where(over, vmax / np.where(over, speed, 1.0), 1.0)
            vx *= scale
            vy *= scale
        px = np.repeat(px, 5) + vx * dt
        py = np.repeat(py, 5) + vy * dt
        for p, v in ((px, vx), (py, vy)):
            hi, lo = p > box, p < -box
            if hi.any() or lo.any():
                v[(hi & (v > 0)) | (lo & (v < 0))] = 0.0
                np.clip(p, -box, box, out=p)
        dx = px - (rx + k * dt * rvx)
        dy = py - (ry + k * dt * rvy)
        cost = np.repeat(cost, 5) + np.sqrt(dx * dx + dy * dy)
    return int(np.argmin(cost)) // 5 ** (horizon - 1)


# ----------------------------------------------------------------------------------------------
# Metrics of section 9.


def episode_metrics(e, cfg: Config = Config()):
    """e: e_t for t = 1..T.  Tracking (mean), steady (t = 21..T), settled (t = 51..T), hits."""
    e = np.asarray(e, dtype=np.float64)
    settled = e[50:]
    hits = np.nonzero(e <= cfg.hit_radius)[0]
    return {
        "tracking_error": float(e.mean()),
        "steady_error": float(e[20:].mean()),
        "settled_error": float(settled.mean()),
        "hit_rate": float(np.mean(settled <= cfg.hit_radius)),
        "first_hit_step": int(hits[0] + 1) if hits.size else None,
    }


def run_episode(env: BuoyEnv, controller, actions=None):
    """Roll one episode; returns (actions, list of (obs, rewards, info)) and e_t."""
    obs = env.reset()
    taken, steps, e = [], [], []
    for t in range(env.cfg.horizon):
        a = actions[t] if actions is not None else controller(obs, env.cfg)
        obs, rew, _, trunc, info = env.step(a)
        taken.append(int(a))
        steps.append((obs, rew, info))
        e.append(obs[4])
        if trunc:
            break
    return taken, steps, np.array(e)
