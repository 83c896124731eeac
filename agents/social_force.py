"""Social-force pedestrian models, batched over B envs, in Numba.

Two models and the Moussaïd group terms (Moussaïd et al., PLoS ONE 2010):

``model="sf"`` — the CrowdNav variant (Chen et al., "Crowd-robot interaction", ICRA 2019, code
``crowd_nav/policy/social_force``; kept by CrowdNav++ and GenSafeNav), an explicit Euler step of
Helbing & Molnár's force balance with an exponential isotropic repulsion::

    Δv_i = dt · [ KI (v_des,i − v_i) + Σ_j A exp((r_i + r_j − d_ij) / B) (p_i − p_j) / d_ij ]
    v_des,i = v_pref,i · unit(g_i − p_i)          (0 at the goal; not capped by the human speed cap)
    v_i ← v_i + Δv_i, rescaled to ‖v_i‖ ≤ v_pref,i

with A = 2 m/s², B = 1 m, KI = 1 s⁻¹. The sum runs over the perceived agents j ≠ i.

``model="sf_hm"`` — D. Helbing, P. Molnár, "Social force model for pedestrian dynamics", Phys. Rev. E 51,
4282 (1995), §II (cited by term; equation numbering is not reproduced here): the acceleration term
(v₀ e − v)/τ with τ = 0.5 s; the repulsive potential V_ab(b) = V₀ exp(−b/σ) with the elliptical
2b = √((‖r_ab‖ + ‖r_ab − Δt v_b e_b‖)² − (Δt v_b)²), V₀ = 10 m²/s² (CrowdNav's value), σ = 0.3 m, force
f_ab = −∇_{r_ab} V_ab (analytic gradient here); the field-of-view weight w = 1 when the other is within ±50°
of the desired direction e_a (our choice; HM95 uses 2φ = 200°, i.e. ±100°), c = 0.5 outside; and
v ← v + Δt F, capped at 1.3 v₀ (v₀ = preferred speed). e_b is b's desired direction and v_b its current
speed, as in the ``socialforce`` package (Kreiss) that CrowdNav wraps; Δt is the env step. Radii are not
used (point pedestrians, as in HM95).

Static obstacles (polygons; ``obstacle_edges`` / ``obstacle_starts`` as from
``crowdgrid.envs.scenarios.obstacle_arrays``) add one repulsion per polygon, from its nearest point, to the
force before the speed cap (:func:`obstacle_acceleration`):

* ``"sf"`` — our extension of the CrowdNav model (which has none), its human–human term with the polygon
  as a zero-radius neighbour: A exp((r_i − d_iP) / B) n_iP;
* ``"sf_hm"`` — HM95's boundary potential U_iB = U₀ exp(−d_iP / R), force (U₀ / R) exp(−d_iP / R) n_iP with
  U₀ = 10 m²/s², R = 0.2 m (HM95's values);

d_iP the distance from i's centre to polygon P (negative inside it) and n_iP the unit vector from P's
nearest point to i (pointing out of P also from inside; within 1 nm of the boundary, the nearest edge's
outward normal).

Group terms (``moussaid_group_acceleration``): M. Moussaïd, N. Perozo, S. Garnier, D. Helbing,
G. Theraulaz, "The walking behaviour of pedestrian social groups and its impact on crowd dynamics",
PLoS ONE 5(4): e10047 (2010), the group force of its Methods (cited by term):

* f_vis = −β₁ α V_i, α the head rotation needed to keep the group's centre of mass within the ±90° vision
  field (our simplification: the angle by which the centroid of the other members lies outside ±90° of the
  walking direction);
* f_att = q_A β₂ U_i, U_i the unit vector to the centroid of the other members, q_A = 1 beyond (n − 1)/2 m;
* f_rep = Σ_k q_R β₃ W_ik, W_ik the unit vector from member k to i, q_R = 1 within 0.55 m;
* β₁ = 4, β₂ = 3, β₃ = 1.

Edge cases never produce NaN: coincident agents push apart along ±x by index order, an agent at its goal
has v_des = 0, and the HM potential uses b ≥ 10⁻⁶ m.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from crowdgrid.agents.geometry import nearest_on_polygon

__all__ = [
    "moussaid_group_acceleration",
    "obstacle_acceleration",
    "social_force_group_step",
    "social_force_step",
]

HM_TAU = 0.5
"""HM95 relaxation time τ [s]."""
HM_V0 = 10.0
"""HM95 repulsion strength V₀ [m²/s²] (CrowdNav's value)."""
HM_SIGMA = 0.3
"""HM95 repulsion range σ [m]."""
HM_HALF_ANGLE_DEG = 50.0
"""Half-angle of the HM field of view [deg] (HM95 uses 100°)."""
HM_OUT_OF_VIEW = 0.5
"""HM weight c for others outside the field of view."""
HM_SPEED_FACTOR = 1.3
"""HM speed cap as a multiple of the preferred speed."""
HM_U0 = 10.0
"""HM95 boundary (wall) potential strength U₀ [m²/s²]."""
HM_R = 0.2
"""HM95 boundary potential range R [m]."""


@nb.njit(cache=True)
def _obstacle_force(position, radius, compute, edges, starts, strength, length, use_radius, out):
    """out[b, i] += strength · exp((r_i − d) / length) · n over polygons (r_i = 0 unless ``use_radius``)."""
    n_env, n = position.shape[0], position.shape[1]
    for b in range(n_env):
        for i in range(n):
            if not compute[b, i]:
                continue
            x = position[b, i, 0]
            y = position[b, i, 1]
            r = radius[b, i] if use_radius else 0.0
            for p in range(starts.shape[0] - 1):
                best, bx, by, nxo, nyo, inside = nearest_on_polygon(x, y, edges, starts[p], starts[p + 1])
                if best > 1e-9:
                    ux, uy = (x - bx) / best, (y - by) / best
                    if inside:
                        ux, uy = -ux, -uy
                else:  # on the boundary (to rounding): the offset has no reliable direction
                    ux, uy = nxo, nyo
                d = -best if inside else best
                f = strength * np.exp((r - d) / length)
                out[b, i, 0] += f * ux
                out[b, i, 1] += f * uy
    return out


def obstacle_acceleration(
    position, radius, compute, obstacle_edges, obstacle_starts, *, model: str = "sf", A: float = 2.0,
    B: float = 1.0,
) -> np.ndarray:  # fmt: skip
    """(B, N, 2) [m/s²] repulsion of static polygons on the ``compute`` rows (0 elsewhere); see the module
    docstring. ``obstacle_edges`` (E, 4) [x0, y0, x1, y1] of CCW polygons, ``obstacle_starts`` (P + 1,)."""
    position = np.ascontiguousarray(position, dtype=np.float64)
    if position.ndim != 3 or position.shape[2] != 2:
        raise ValueError(f"position must have shape (B, N, 2), got {position.shape}")
    radius = _as(radius, np.float64, position.shape[:2], "radius")
    compute = _as(compute, np.bool_, position.shape[:2], "compute")
    edges = np.ascontiguousarray(obstacle_edges, dtype=np.float64).reshape(-1, 4)
    starts = np.ascontiguousarray(obstacle_starts, dtype=np.int64)
    if starts.ndim != 1 or starts.size < 1 or starts[0] != 0 or starts[-1] != edges.shape[0]:
        raise ValueError(f"obstacle_starts must run 0..{edges.shape[0]} (polygon edge ranges), got {starts}")
    if model == "sf":
        strength, length, use_radius = float(A), float(B), True
    elif model == "sf_hm":
        strength, length, use_radius = HM_U0 / HM_R, HM_R, False
    else:
        raise ValueError(f"model must be 'sf' or 'sf_hm', got {model!r}")
    out = np.zeros_like(position)
    return _obstacle_force(position, radius, compute, edges, starts, strength, length, use_radius, out)


@nb.njit(cache=True)
def _unit_or_axis(dx, dy, i, j):
    """unit(dx, dy), or ±x by index order if the vector is zero (coincident agents)."""
    d = np.sqrt(dx * dx + dy * dy)
    if d > 0.0:
        return dx / d, dy / d, d
    if i < j:
        return -1.0, 0.0, 0.0
    return 1.0, 0.0, 0.0


@nb.njit(cache=True)
def _sf_crowdnav(position, velocity, radius, goal, v_pref, compute, perceived, dt, A, B, KI, extra, out):
    """CrowdNav SF; ``extra`` (B, N, 2) [m/s²] is added to the force before the cap ((0, 0, 2): none)."""
    use_extra = extra.shape[0] > 0
    n_env, n = position.shape[0], position.shape[1]
    for b in range(n_env):
        for i in range(n):
            vx = velocity[b, i, 0]
            vy = velocity[b, i, 1]
            if not compute[b, i]:
                out[b, i, 0] = vx
                out[b, i, 1] = vy
                continue
            gx = goal[b, i, 0] - position[b, i, 0]
            gy = goal[b, i, 1] - position[b, i, 1]
            gd = np.sqrt(gx * gx + gy * gy)
            if gd > 0.0:
                dvx = KI * (v_pref[b, i] * gx / gd - vx)
                dvy = KI * (v_pref[b, i] * gy / gd - vy)
            else:
                dvx = -KI * vx
                dvy = -KI * vy
            for j in range(n):
                if j == i or not perceived[b, j]:
                    continue
                ex, ey, d = _unit_or_axis(
                    position[b, i, 0] - position[b, j, 0], position[b, i, 1] - position[b, j, 1], i, j
                )
                f = A * np.exp((radius[b, i] + radius[b, j] - d) / B)
                dvx += f * ex
                dvy += f * ey
            if use_extra:
                dvx += extra[b, i, 0]
                dvy += extra[b, i, 1]
            nx = vx + dt * dvx
            ny = vy + dt * dvy
            speed = np.sqrt(nx * nx + ny * ny)
            if speed > v_pref[b, i]:
                scale = v_pref[b, i] / speed
                nx *= scale
                ny *= scale
            out[b, i, 0] = nx
            out[b, i, 1] = ny
    return out


@nb.njit(cache=True)
def _sf_helbing_molnar(position, velocity, goal, v_pref, compute, perceived, dt, extra, out):
    """HM95 step; ``extra`` (B, N, 2) [m/s²] is added to the force before the cap ((0, 0, 2): none)."""
    use_extra = extra.shape[0] > 0
    n_env, n = position.shape[0], position.shape[1]
    cos_phi = np.cos(HM_HALF_ANGLE_DEG * np.pi / 180.0)
    inv_sigma = 1.0 / HM_SIGMA
    for b in range(n_env):
        # desired directions e and speeds of everyone (e = 0 at the goal)
        ex = np.zeros(n)
        ey = np.zeros(n)
        for k in range(n):
            gx = goal[b, k, 0] - position[b, k, 0]
            gy = goal[b, k, 1] - position[b, k, 1]
            gd = np.sqrt(gx * gx + gy * gy)
            if gd > 0.0:
                ex[k] = gx / gd
                ey[k] = gy / gd
        for a in range(n):
            vx = velocity[b, a, 0]
            vy = velocity[b, a, 1]
            if not compute[b, a]:
                out[b, a, 0] = vx
                out[b, a, 1] = vy
                continue
            v0 = v_pref[b, a]
            fx = (v0 * ex[a] - vx) / HM_TAU
            fy = (v0 * ey[a] - vy) / HM_TAU
            for c in range(n):
                if c == a or not perceived[b, c]:
                    continue
                rx = position[b, a, 0] - position[b, c, 0]
                ry = position[b, a, 1] - position[b, c, 1]
                if rx == 0.0 and ry == 0.0:
                    rx = -1e-9 if a < c else 1e-9
                step = dt * np.sqrt(velocity[b, c, 0] ** 2 + velocity[b, c, 1] ** 2)
                sx = rx - step * ex[c]
                sy = ry - step * ey[c]
                n1 = np.sqrt(rx * rx + ry * ry)
                n2 = np.sqrt(sx * sx + sy * sy)
                in_sqrt = (n1 + n2) ** 2 - step * step
                bb = 0.5 * np.sqrt(max(in_sqrt, 0.0))
                bb = max(bb, 1e-6)
                # ∇_r b = (n1 + n2) / (4 b) · (r/n1 + s/n2); f = (V0/σ) e^{−b/σ} ∇b
                g = (n1 + n2) / (4.0 * bb)
                gx = g * (rx / n1 + (sx / n2 if n2 > 0.0 else 0.0))
                gy = g * (ry / n1 + (sy / n2 if n2 > 0.0 else 0.0))
                mag = HM_V0 * inv_sigma * np.exp(-bb * inv_sigma)
                pfx = mag * gx
                pfy = mag * gy
                # field of view: −f points (roughly) from a towards c
                fnorm = np.sqrt(pfx * pfx + pfy * pfy)
                w = 1.0 if (-(ex[a] * pfx + ey[a] * pfy)) > fnorm * cos_phi else HM_OUT_OF_VIEW
                fx += w * pfx
                fy += w * pfy
            if use_extra:
                fx += extra[b, a, 0]
                fy += extra[b, a, 1]
            nx = vx + dt * fx
            ny = vy + dt * fy
            cap = HM_SPEED_FACTOR * v0
            speed = np.sqrt(nx * nx + ny * ny)
            if speed > cap:
                scale = cap / speed
                nx *= scale
                ny *= scale
            out[b, a, 0] = nx
            out[b, a, 1] = ny
    return out


@nb.njit(cache=True)
def _moussaid(position, velocity, group, compute, beta1, beta2, beta3, rep_dist, out):
    n_env, n = position.shape[0], position.shape[1]
    half_view = 0.5 * np.pi
    for b in range(n_env):
        for i in range(n):
            out[b, i, 0] = 0.0
            out[b, i, 1] = 0.0
            g = group[b, i]
            if not compute[b, i] or g < 0:
                continue
            cx = 0.0
            cy = 0.0
            m = 0
            for k in range(n):
                if k != i and group[b, k] == g:
                    cx += position[b, k, 0]
                    cy += position[b, k, 1]
                    m += 1
            if m == 0:
                continue
            cx = cx / m - position[b, i, 0]
            cy = cy / m - position[b, i, 1]
            dc = np.sqrt(cx * cx + cy * cy)
            ax = 0.0
            ay = 0.0
            vx = velocity[b, i, 0]
            vy = velocity[b, i, 1]
            speed = np.sqrt(vx * vx + vy * vy)
            if speed > 0.0 and dc > 0.0:
                cos_angle = (vx * cx + vy * cy) / (speed * dc)
                angle = np.arccos(min(1.0, max(-1.0, cos_angle)))
                if angle > half_view:
                    ax -= beta1 * (angle - half_view) * vx
                    ay -= beta1 * (angle - half_view) * vy
            if dc > 0.5 * m and dc > 0.0:  # (n − 1)/2 m with n = m + 1 members
                ax += beta2 * cx / dc
                ay += beta2 * cy / dc
            for k in range(n):
                if k == i or group[b, k] != g:
                    continue
                ux, uy, d = _unit_or_axis(
                    position[b, i, 0] - position[b, k, 0], position[b, i, 1] - position[b, k, 1], i, k
                )
                if d < rep_dist:
                    ax += beta3 * ux
                    ay += beta3 * uy
            out[b, i, 0] = ax
            out[b, i, 1] = ay
    return out


_NO_EXTRA = np.zeros((0, 0, 2))


def _as(x, dtype, shape, name):
    a = np.ascontiguousarray(x, dtype=dtype)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    return a


@nb.njit(cache=True)
def _bad_field(position, velocity, goal, radius, v_pref, compute, perceived):
    """0-4: index into ("position", "velocity", "goal", "radius", "v_pref") of the first bad field, or -1."""
    for b in range(position.shape[0]):
        for i in range(position.shape[1]):
            if not (compute[b, i] or perceived[b, i]):
                continue
            for k in range(2):
                if not np.isfinite(position[b, i, k]):
                    return 0
                if not np.isfinite(velocity[b, i, k]):
                    return 1
                if not np.isfinite(goal[b, i, k]):
                    return 2
            if not (radius[b, i] >= 0.0 and np.isfinite(radius[b, i])):
                return 3
            if compute[b, i] and not (v_pref[b, i] >= 0.0 and np.isfinite(v_pref[b, i])):
                return 4
    return -1


_FIELDS = ("position", "velocity", "goal", "radius", "v_pref")


def _prepare(position, velocity, radius, goal, v_pref, compute, perceived, dt):
    position = np.ascontiguousarray(position, dtype=np.float64)
    if position.ndim != 3 or position.shape[2] != 2:
        raise ValueError(f"position must have shape (B, N, 2), got {position.shape}")
    s2, s1 = position.shape, position.shape[:2]
    velocity = _as(velocity, np.float64, s2, "velocity")
    radius = _as(radius, np.float64, s1, "radius")
    goal = _as(goal, np.float64, s2, "goal")
    v_pref = _as(v_pref, np.float64, s1, "v_pref")
    compute = _as(compute, np.bool_, s1, "compute")
    perceived = _as(perceived, np.bool_, s1, "perceived")
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be > 0 and finite, got {dt}")
    bad = _bad_field(position, velocity, goal, radius, v_pref, compute, perceived)
    if bad >= 0:
        raise ValueError(f"{_FIELDS[bad]} has non-finite or negative entries on active agents")
    return position, velocity, radius, goal, v_pref, compute, perceived


def _check_sf_params(A, B, KI):
    for name, value in (("A", A), ("B", B), ("KI", KI)):
        if not math.isfinite(value) or (name == "B" and value <= 0.0) or value < 0.0:
            raise ValueError(f"{name} must be finite and {'> 0' if name == 'B' else '>= 0'}, got {value}")


def social_force_step(
    position,
    velocity,
    radius,
    goal,
    v_pref,
    compute,
    perceived,
    *,
    dt: float = 0.25,
    model: str = "sf",
    A: float = 2.0,
    B: float = 1.0,
    KI: float = 1.0,
    obstacle_edges=None,
    obstacle_starts=None,
) -> np.ndarray:
    """New social-force velocities of all agents of B envs, synchronously from the state at t.

    Args:
        position: (B, N, 2) [m].
        velocity: (B, N, 2) [m/s].
        radius: (B, N) [m] physical radii (used by ``"sf"`` only).
        goal: (B, N, 2) [m].
        v_pref: (B, N) [m/s] preferred speeds (the ``"sf"`` cap; v₀ of ``"sf_hm"``).
        compute: (B, N) bool, rows to update (others are returned = ``velocity``).
        perceived: (B, N) bool, who repels others.
        dt: step [s].
        model: ``"sf"`` (CrowdNav) or ``"sf_hm"`` (Helbing–Molnár 1995).
        A: ``"sf"`` interaction strength [m/s²].
        B: ``"sf"`` interaction range [m].
        KI: ``"sf"`` inverse relaxation time [1/s].
        obstacle_edges, obstacle_starts: static polygons (:func:`obstacle_acceleration`); None: none.

    Returns:
        (B, N, 2) float64 new velocities [m/s]; ‖v‖ ≤ v_pref (``"sf"``) or ≤ 1.3 v_pref (``"sf_hm"``).

    Raises:
        ValueError: naming the field, for wrong shapes, non-finite or negative entries on active agents,
            an unknown ``model`` or bad scalars.
    """
    args = _prepare(position, velocity, radius, goal, v_pref, compute, perceived, dt)
    out = np.empty_like(args[0])
    if model not in ("sf", "sf_hm"):
        raise ValueError(f"model must be 'sf' or 'sf_hm', got {model!r}")
    if model == "sf":
        _check_sf_params(A, B, KI)
    extra = _NO_EXTRA
    if obstacle_edges is not None and len(obstacle_edges):
        extra = obstacle_acceleration(
            args[0], args[2], args[5], obstacle_edges, obstacle_starts, model=model, A=A, B=B
        )
    if model == "sf":
        return _sf_crowdnav(*args, float(dt), float(A), float(B), float(KI), extra, out)
    position, velocity, _radius, goal, v_pref, compute, perceived = args
    return _sf_helbing_molnar(position, velocity, goal, v_pref, compute, perceived, float(dt), extra, out)


def moussaid_group_acceleration(
    position,
    velocity,
    group,
    compute,
    *,
    beta1: float = 4.0,
    beta2: float = 3.0,
    beta3: float = 1.0,
    repulsion_distance: float = 0.55,
) -> np.ndarray:
    """Moussaïd et al. (2010) group accelerations f_vis + f_att + f_rep [m/s²], (B, N, 2).

    Args:
        position: (B, N, 2) [m].
        velocity: (B, N, 2) [m/s].
        group: (B, N) int64 group id (-1 = none; no force).
        compute: (B, N) bool rows to compute (others get 0).
        beta1: gaze (vision) strength β₁ [1/s per rad].
        beta2: coherence (attraction) strength β₂ [m/s²], active beyond (n − 1)/2 m from the centroid.
        beta3: repulsion strength β₃ [m/s²] between members closer than ``repulsion_distance``.
        repulsion_distance: [m].
    """
    position = np.ascontiguousarray(position, dtype=np.float64)
    if position.ndim != 3 or position.shape[2] != 2:
        raise ValueError(f"position must have shape (B, N, 2), got {position.shape}")
    velocity = _as(velocity, np.float64, position.shape, "velocity")
    group = _as(group, np.int64, position.shape[:2], "group")
    compute = _as(compute, np.bool_, position.shape[:2], "compute")
    out = np.empty_like(position)
    return _moussaid(
        position,
        velocity,
        group,
        compute,
        float(beta1),
        float(beta2),
        float(beta3),
        float(repulsion_distance),
        out,
    )


def social_force_group_step(
    position,
    velocity,
    radius,
    goal,
    v_pref,
    compute,
    perceived,
    group,
    *,
    dt: float = 0.25,
    A: float = 2.0,
    B: float = 1.0,
    KI: float = 1.0,
    obstacle_edges=None,
    obstacle_starts=None,
) -> np.ndarray:
    """``group_model="moussaid"``: the CrowdNav SF step plus dt × the Moussaïd group acceleration.

    The group term is added before the ‖v‖ ≤ v_pref rescaling, so the speed cap still holds. Arguments as in
    :func:`social_force_step` and :func:`moussaid_group_acceleration`.
    """
    args = _prepare(position, velocity, radius, goal, v_pref, compute, perceived, dt)
    _check_sf_params(A, B, KI)
    acc = moussaid_group_acceleration(args[0], args[1], group, args[5])
    if obstacle_edges is not None and len(obstacle_edges):
        acc += obstacle_acceleration(args[0], args[2], args[5], obstacle_edges, obstacle_starts, A=A, B=B)
    out = np.empty_like(args[0])
    return _sf_crowdnav(*args, float(dt), float(A), float(B), float(KI), acc, out)
