"""Cohesive pedestrian groups: partition of the humans and line-abreast formation velocities.

Our definition (the seed paper's "Groups" OOD shift names the scenario but its code is not public):

* **Partition.** All N humans form groups of sizes drawn from U{2, 3, 4}. A leftover single human joins a
  group smaller than 4; if there is none, a 4 splits into 3 + 2. Members of a group occupy contiguous slots.
* **Formation.** Members walk line-abreast, perpendicular to the heading ĥ = unit(G − c̄) (G the shared goal,
  c̄ the centroid); adjacent slots are r_a + r_b + spacing apart (spacing 0.1 m), centred on c̄: the signed
  lateral offsets o_m. Slots follow the members' current lateral order (our choice: a turning group does
  not make its members cross over).
* **Motion** (ORCA with group attraction). s_g = min(cap, min_m v_pref,m);
  u_m = s_g ĥ + k_f (c̄ + o_m ĥ⊥ − p_m), clipped to 1.3 s_g, with k_f = 1 s⁻¹; v_max = 1.3 s_g. Intra-group
  pairs use ORCA safety space 0.02 m (``orca_step(group=...)``).

The Moussaïd et al. (2010) alternative (``group_model="moussaid"``: social force (a) plus the gaze, coherence
and repulsion terms) is :func:`crowdgrid.agents.social_force.social_force_group_step`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["formation_offsets", "formation_velocities", "group_speed", "partition_groups"]

GROUP_SPEED_FACTOR = 1.3
"""v_max and the preferred-velocity clip of a group member, as a multiple of the group speed s_g."""


def partition_groups(num_humans: int, rng: np.random.Generator) -> np.ndarray:
    """Group sizes (sum = ``num_humans``), each in {2, 3, 4}; ``num_humans`` must be 0 or ≥ 2."""
    if num_humans == 1:
        raise ValueError("num_humans must be 0 or >= 2 to form groups")
    sizes: list[int] = []
    remaining = num_humans
    while remaining > 0:
        s = int(rng.integers(2, 5))
        s = min(s, remaining)
        sizes.append(s)
        remaining -= s
    if sizes and sizes[-1] == 1:
        sizes.pop()
        smaller = [i for i, s in enumerate(sizes) if s < 4]
        if smaller:
            sizes[smaller[0]] += 1
        else:  # all are 4: one 4 + the leftover 1 becomes 3 + 2
            sizes[0] = 3
            sizes.append(2)
    return np.asarray(sizes, dtype=np.int64)


def formation_offsets(radii: np.ndarray, spacing: float = 0.1) -> np.ndarray:
    """Signed lateral offsets o_m [m] of members with ``radii`` in line-abreast order, centred on 0."""
    radii = np.asarray(radii, dtype=np.float64)
    if radii.size == 0:
        return np.zeros(0)
    gaps = radii[:-1] + radii[1:] + spacing
    t = np.concatenate([[0.0], np.cumsum(gaps)])
    return t - t.mean()


def group_speed(v_pref: np.ndarray, cap: float | None) -> float:
    """s_g = min(cap, min v_pref) [m/s] (cap None: min v_pref)."""
    s = float(np.min(v_pref))
    return s if cap is None else min(s, cap)


@njit(cache=True)
def formation_velocities(
    position, goal, radius, group, v_pref, cap, gain, spacing, out_pref, out_max_speed
):  # pragma: no cover
    """Preferred velocities and v_max of every group member, in place.

    Slots are assigned by the members' current lateral order along ĥ⊥ (so a group whose heading turns does
    not make its members cross over), then spaced r_a + r_b + ``spacing`` apart and centred on c̄.

    Args:
        position: (B, A, 2) [m]. goal: (B, A, 2) [m] (members share their group goal).
        radius: (B, A) [m]. group: (B, A) int64 ids of contiguous members, -1 = not in a group (skipped).
        v_pref: (B, A) [m/s]. cap: preferred-speed cap [m/s] (<= 0 means none). gain: k_f [1/s].
        spacing: edge gap between adjacent slots [m].
        out_pref: (B, A, 2) [m/s] written for members. out_max_speed: (B, A) [m/s] written for members.
    """
    B, A = group.shape
    lateral = np.empty(A)
    order = np.empty(A, np.int64)
    offset = np.empty(A)
    for b in range(B):
        i = 0
        while i < A:
            g = group[b, i]
            if g < 0:
                i += 1
                continue
            j = i
            while j < A and group[b, j] == g:
                j += 1
            n = j - i
            cx = 0.0
            cy = 0.0
            s = 1e300
            for m in range(i, j):
                cx += position[b, m, 0]
                cy += position[b, m, 1]
                if v_pref[b, m] < s:
                    s = v_pref[b, m]
            cx /= n
            cy /= n
            if cap > 0.0 and cap < s:
                s = cap
            hx = goal[b, i, 0] - cx
            hy = goal[b, i, 1] - cy
            hn = np.sqrt(hx * hx + hy * hy)
            if hn > 0.0:
                hx /= hn
                hy /= hn
            else:
                hx = 0.0
                hy = 0.0
            px = -hy
            py = hx
            # lateral order (insertion sort by the projection on ĥ⊥; ties by slot)
            for q in range(n):
                m = i + q
                lat = (position[b, m, 0] - cx) * px + (position[b, m, 1] - cy) * py
                k = q
                while k > 0 and lateral[k - 1] > lat:
                    lateral[k] = lateral[k - 1]
                    order[k] = order[k - 1]
                    k -= 1
                lateral[k] = lat
                order[k] = m
            t = 0.0
            mean = 0.0
            for q in range(n):
                if q > 0:
                    t += radius[b, order[q - 1]] + radius[b, order[q]] + spacing
                offset[q] = t
                mean += t
            mean /= n
            vmax = GROUP_SPEED_FACTOR * s
            for q in range(n):
                m = order[q]
                o = offset[q] - mean
                ux = s * hx + gain * (cx + o * px - position[b, m, 0])
                uy = s * hy + gain * (cy + o * py - position[b, m, 1])
                un = np.sqrt(ux * ux + uy * uy)
                if un > vmax and un > 0.0:
                    ux *= vmax / un
                    uy *= vmax / un
                out_pref[b, m, 0] = ux
                out_pref[b, m, 1] = uy
                out_max_speed[b, m] = vmax
            i = j
