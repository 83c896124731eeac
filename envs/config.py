"""Configuration of the continuous crowd-navigation environment (``crowdgrid/CrowdNav-v0`` and presets).

One frozen dataclass, :class:`CrowdConfig`, describes a run. Its defaults are the CrowdNav++ setting
(Liu et al., ICRA 2023) used by the seed paper (Yao et al., *Towards Generalizable Safety in Crowd Navigation
via Conformal Uncertainty Handling*, CoRL 2025; code GenSafeNav).
Presets for the OOD shifts and the extra scenarios come from :meth:`CrowdConfig.preset`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

__all__ = ["SCENARIOS", "CrowdConfig", "DENSE_AREA", "DENSE_HALF_WIDTH", "apply_max_cycles"]

SCENARIOS: tuple[str, ...] = ("default", "rushing", "social_force", "groups", "square", "dense")
"""Preset names accepted by :meth:`CrowdConfig.preset` and ``crowd_nav_v0.parallel_env(scenario=...)``."""

DENSE_HALF_WIDTH = 4.0
"""Half-width of the dense-crowd region Q = [-4, 4]^2 [m] (64 m², the dense layout's area)."""
DENSE_AREA = (2 * DENSE_HALF_WIDTH) ** 2
"""Area of Q [m^2] (64)."""

_LAYOUTS = ("circle", "square", "dense")
_HUMAN_MODELS = ("orca", "sf", "sf_hm")
_PREDICTORS = ("cv", "learned", "truth", "none")
_UNCERTAINTIES = ("dtaci", "aci", "none")
_ACI_LOSSES = ("corrected", "seed")
_REWARDS = ("gensafenav", "crowdnavpp")
_OBS_MODES = ("dict", "flat")
_GROUP_MODELS = ("orca", "moussaid")

MIN_DT = 1e-3
"""Smallest time step [s] (below it an episode of ``max_steps`` covers no motion)."""
MAX_SPEED = 10.0
"""Upper bound of every speed field [m/s] (a running person is below 10 m/s)."""
MAX_RADIUS = 2.0
"""Upper bound of the robot's and the humans' radii [m]."""
MAX_LENGTH = 1000.0
"""Upper bound of every length field (arena, sensor range, distances) [m]."""
MAX_HUMANS = 1000
"""Upper bound of ``num_humans``."""
MAX_CIRCLE_COVER = 0.6
"""Circle crossing: the largest share of the spawn band (the circle swept by the 2 m start noise, about
16 R + 4 m^2) the humans' starts and goals may cover, as discs of radius ``human_radius_max +
spawn_clearance / 2``. Random placement jams near 0.7 (1 % of the resets failed at 0.70 with the default
radii, 10 % at 0.73 with R = 5 m; none in 300 at 0.67)."""


def apply_max_cycles(kwargs: dict[str, Any]) -> dict[str, Any]:
    """``kwargs`` with PettingZoo's ``max_cycles`` renamed to ``max_steps`` (a copy; used by both envs).

    Raises ``ValueError`` naming both keywords if they are given with different values.
    """
    if "max_cycles" not in kwargs:
        return kwargs
    kwargs = dict(kwargs)
    cycles = kwargs.pop("max_cycles")
    if "max_steps" in kwargs and kwargs["max_steps"] != cycles:
        raise ValueError(f"max_cycles={cycles!r} contradicts max_steps={kwargs['max_steps']!r}")
    kwargs["max_steps"] = cycles
    return kwargs


def _normalise_obstacles(value: Any) -> tuple[tuple[tuple[float, float], ...], ...]:
    """Validate ``CrowdConfig.obstacles`` and return it as a tuple of CCW polygons of float pairs.

    Raises ``ValueError`` naming ``CrowdConfig.obstacles`` (and the polygon index) for anything that is not a
    sequence of simple polygons with ≥ 3 finite vertices, no zero-length edge and a non-zero area.
    """

    def bad(why: str) -> ValueError:
        return ValueError(f"CrowdConfig.obstacles {why}")

    if value is None:
        return ()
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        raise bad(f"must be a tuple of polygons, got {value!r}")
    out = []
    for k, poly in enumerate(value):
        try:
            verts = [(float(v[0]), float(v[1])) for v in poly if len(v) == 2]
            n_in = len(poly)
        except (TypeError, ValueError, IndexError):
            raise bad(f"[{k}] must be a sequence of (x, y) vertices, got {poly!r}") from None
        if len(verts) != n_in:
            raise bad(f"[{k}] must be a sequence of (x, y) vertices, got {poly!r}")
        if len(verts) < 3:
            raise bad(f"[{k}] needs >= 3 vertices, got {len(verts)}")
        if not all(math.isfinite(x) and math.isfinite(y) for x, y in verts):
            raise bad(f"[{k}] has non-finite vertices: {verts}")
        n = len(verts)
        for i in range(n):
            (x0, y0), (x1, y1) = verts[i], verts[(i + 1) % n]
            if x0 == x1 and y0 == y1:
                raise bad(f"[{k}] has a zero-length edge at vertex {i}")
        area2 = sum(
            verts[i][0] * verts[(i + 1) % n][1] - verts[(i + 1) % n][0] * verts[i][1] for i in range(n)
        )
        if not abs(area2) > 1e-12:
            raise bad(f"[{k}] has zero area (collinear vertices)")
        for i in range(n):  # simple: no two non-adjacent edges intersect
            for j in range(i + 2, n):
                if i == 0 and j == n - 1:
                    continue
                if _segments_intersect(verts[i], verts[(i + 1) % n], verts[j], verts[(j + 1) % n]):
                    raise bad(f"[{k}] is not a simple polygon (edges {i} and {j} intersect)")
        if area2 < 0:  # clockwise -> counter-clockwise (RVO2 needs CCW)
            verts = verts[::-1]
        out.append(tuple(verts))
    return tuple(out)


def _segments_intersect(a, b, c, d) -> bool:
    """Closed segments ab and cd intersect (orientation test, collinear overlap included)."""

    def orient(p, q, r) -> float:
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    def on(p, q, r) -> bool:
        return min(p[0], q[0]) <= r[0] <= max(p[0], q[0]) and min(p[1], q[1]) <= r[1] <= max(p[1], q[1])

    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    if ((o1 > 0 and o2 < 0) or (o1 < 0 and o2 > 0)) and ((o3 > 0 and o4 < 0) or (o3 < 0 and o4 > 0)):
        return True
    return (
        (o1 == 0 and on(a, b, c))
        or (o2 == 0 and on(a, b, d))
        or (o3 == 0 and on(c, d, a))
        or (o4 == 0 and on(c, d, b))
    )


@dataclass(frozen=True, slots=True)
class CrowdConfig:
    """Every parameter of a crowd-navigation run (SI units; defaults = CrowdNav++ / GenSafeNav setting).

    Validated in ``__post_init__``: a bad value raises ``ValueError`` naming the field.
    """

    # --- scenario -------------------------------------------------------------------------------------
    scenario: str = "default"
    """Preset this config was built from (informational; one of :data:`SCENARIOS`)."""
    layout: str = "circle"
    """Spawn/goal sampler: ``"circle"`` (CrowdNav circle crossing), ``"square"`` (CrowdNav square crossing)
    or ``"dense"`` (uniform placement and waypoints in [-4, 4]^2, after Trautman et al. 2013)."""
    num_humans: int = 20
    """Number of simulated humans N (fixed per episode); ``layout="dense"`` needs round(64 density)."""
    density: float = 0.5
    """Crowd density ρ [people/m^2] of the dense layout (0 ≤ ρ ≤ 1; only used when ``layout="dense"``)."""
    arena_half_width: float = 6.0
    """Robot start and goal are drawn from U(-a, a)^2 [m] (circle and square layouts)."""
    robot_min_start_goal: float = 8.0
    """Robot start and goal are redrawn until at least this far apart [m] (≤ 2 ``arena_half_width``)."""
    circle_radius: float = 6.0 * math.sqrt(2.0)
    """Circle-crossing radius R [m] (6√2 ≈ 8.485)."""
    square_width: float = 10.0
    """Square-crossing width W [m]."""
    spawn_clearance: float = 0.25
    """Extra clearance [m] kept between a new human and every agent's position (and goal, circle crossing)."""
    dense_gap: float = 0.05
    """Minimum edge gap [m] between humans placed by the dense layout."""
    obstacles: tuple[tuple[tuple[float, float], ...], ...] = ()
    """Static polygonal obstacles: a tuple of polygons, each a tuple of ≥ 3 (x, y) vertices [m] (lists are
    accepted). Validated (finite, no zero-length edge, non-zero area, simple) and stored counter-clockwise
    (clockwise input is reversed). ORCA humans avoid them with RVO2 obstacle lines, social-force humans
    feel one repulsion per polygon (``agents.social_force.obstacle_acceleration``); robot contact (centre
    within r_r of an edge, or inside) is a collision; spawns, goals and goal changes keep
    r + ``spawn_clearance`` away. Not in the observation (``world_view()`` has
    them). Default ``()``: none."""

    # --- time -----------------------------------------------------------------------------------------
    dt: float = 0.25
    """Simulation time step [s]."""
    max_steps: int = 200
    """Episode step limit (truncation); 200 steps = 50 s. ``max_cycles`` is accepted as an alias."""

    # --- robot ----------------------------------------------------------------------------------------
    robot_radius: float = 0.3
    """Robot radius r_r [m]."""
    robot_v_pref: float = 1.0
    """Robot preferred (= maximum) speed [m/s]; longer actions are norm-rescaled to it."""
    sensor_range: float = 5.0
    """A human is visible iff its edge-to-edge distance to the robot is ≤ this [m] (360° sensor)."""
    robot_visible: bool = False
    """Whether the humans see (and avoid) the robot. Default False (CrowdNav++); True for ``dense``."""

    # --- humans ---------------------------------------------------------------------------------------
    human_model: str = "orca"
    """Behaviour model: ``"orca"`` (RVO2 semantics), ``"sf"`` (CrowdNav social force) or ``"sf_hm"``."""
    human_radius_min: float = 0.3
    """Lower bound of the human radius U(min, max) [m]."""
    human_radius_max: float = 0.5
    """Upper bound of the human radius [m] (equal bounds give a fixed radius)."""
    human_v_pref_min: float = 0.5
    """Lower bound of the human preferred speed U(min, max) [m/s]."""
    human_v_pref_max: float = 1.5
    """Upper bound of the human preferred speed [m/s]."""
    human_pref_speed_cap: float | None = 1.0
    """Cap on the ORCA preferred-velocity magnitude [m/s] (the reference's unit preferred velocity); None
    uses each v_pref."""
    neighbor_dist_min: float = 5.0
    """Lower bound of the per-human ORCA neighbour distance U(min, max) [m]."""
    neighbor_dist_max: float = 10.0
    """Upper bound of the ORCA neighbour distance [m]."""
    time_horizon: float = 5.0
    """ORCA time horizon τ for agents [s]."""
    time_horizon_obst: float = 5.0
    """ORCA time horizon τ_o for obstacles [s]."""
    safety_space: float = 0.15
    """ORCA safety space s added to every radius (r̂ = r + 0.01 + s) [m]."""
    group_safety_space: float = 0.02
    """ORCA safety space within a group [m]."""
    collaboration: float = 0.5
    """ORCA reciprocity (collaboration coefficient) c ∈ (0, 1]; 1 = full responsibility [-]."""
    goal_change_interval: float = 5.0
    """Period of random goal changes [s]; 0 disables them."""
    goal_change_prob: float = 0.5
    """Probability that a human (or group) gets a new goal at each goal-change time [-]."""
    goal_change_noise: float = 0.5
    """Half-width of the goal-change noise ξ ~ U(-h, h)^2, scaled by v_pref [-]."""
    num_rushing: int = 0
    """Number of "rushing" humans (fixed slots 0..n-1): 2 m/s, uncapped, do not yield (our definition)."""
    rushing_speed: float = 2.0
    """Preferred and maximum speed of rushing humans [m/s]."""
    groups: bool = False
    """Cohesive groups of 2–4 walking line-abreast to a shared goal (our definition,
    :mod:`crowdgrid.agents.groups`)."""
    group_model: str = "orca"
    """Group motion: ``"orca"`` (ORCA + formation attraction) or ``"moussaid"`` (SF (a) + Moussaïd terms)."""
    group_gain: float = 1.0
    """Formation attraction gain k_f [1/s]."""
    group_spacing: float = 0.1
    """Edge gap between adjacent group members in formation [m]."""
    group_respawn_dist: float = 0.5
    """A group respawns when its centroid is this close to its goal [m]."""

    # --- observation ----------------------------------------------------------------------------------
    max_observed_humans: int = 20
    """Rows N_o of ``spatial_edges`` (nearest visible humans)."""
    predict_steps: int = 5
    """Prediction horizon K [steps] in the observation (0 when ``predictor="none"``)."""
    obs_mode: str = "dict"
    """``"dict"`` (CrowdNav++ keys) or ``"flat"`` (the 370 values of the dict keys, concatenated in order)."""
    padding_value: float = 15.0
    """Value of padded ``spatial_edges`` rows [m]."""

    # --- prediction, uncertainty, cost ----------------------------------------------------------------
    predictor: str = "cv"
    """Trajectory predictor: ``"cv"`` (constant velocity), ``"learned"``, ``"truth"`` or ``"none"``."""
    uncertainty: str = "dtaci"
    """Conformal radii: ``"dtaci"`` (default), ``"aci"`` or ``"none"`` (zeros)."""
    aci_alpha: float = 0.1
    """Target miscoverage α of the conformal radii [-]."""
    aci_loss: str = "corrected"
    """DtACI expert loss: ``"corrected"`` (1-α pinball) or ``"seed"`` (GenSafeNav's level-space sign)."""
    aci_mode: str = "sample"
    """DtACI output: ``"sample"`` (sampled expert, as the seed) or ``"mean"`` (weighted mean, no RNG)."""
    cost_comfort: float = 0.25
    """Comfort buffer added around each current human position in the cost [m]."""
    cost_factor: float = 10.0
    """Cost scale: c_t = factor · dt · d_t [1/m·s → per-step cost]."""
    cost_predicted_steps: int = 2
    """Number of predicted positions (with conformal radii) in the cost, K_cost."""

    # --- reward ---------------------------------------------------------------------------------------
    reward: str = "gensafenav"
    """Reward table: ``"gensafenav"`` (default) or ``"crowdnavpp"`` (CrowdNav++'s,
    whose discomfort and prediction terms GenSafeNav zeroes)."""
    success_reward: float = 10.0
    """Reward on reaching the goal."""
    collision_penalty: float = -20.0
    """Reward on a collision."""
    danger_distance: float = 0.25
    """Edge distance below which a step is "danger" (reward 0, potential frozen) [m]."""
    potential_factor: float = 2.0
    """Progress reward factor: 2 (Φ − d) per step [1/m]."""
    discomfort_factor: float = 10.0
    """CrowdNav++ danger penalty (d_min − 0.25)·factor·dt [1/(m s)] (``reward="crowdnavpp"`` only)."""

    # --- misc -----------------------------------------------------------------------------------------
    faithful: bool = False
    """Restore the reference's positive-only circle-crossing start noise U(0, 2)^2 (default U(-1, 1)^2): the
    one reference defect fixed by default whose effect on results is unmeasured."""
    metrics: bool = False
    """Emit the ITR/SD metric probes in infos (ground-truth rollouts, ≈ 5× the human-model work)."""
    num_human_agents: int = 0
    """Expose humans 0..k-1 as PettingZoo agents ``human_0`` … (their actions replace the model)."""
    bounded_actions: bool = True
    """Action space ``Box(-v_pref, v_pref, (2,))`` per axis (robot: ``robot_v_pref``; human agents: the
    fastest human speed), which Stable-Baselines3 and other libraries need; ``False``: ``Box(-inf, inf)``.
    Only the space differs: the env norm-rescales every command longer than v_pref either way (ours)."""

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> ValueError:
            return ValueError(f"CrowdConfig.{name} {why}, got {getattr(self, name)!r}")

        choices = {
            "scenario": SCENARIOS,
            "layout": _LAYOUTS,
            "human_model": _HUMAN_MODELS,
            "predictor": _PREDICTORS,
            "uncertainty": _UNCERTAINTIES,
            "aci_loss": _ACI_LOSSES,
            "aci_mode": ("sample", "mean"),
            "reward": _REWARDS,
            "obs_mode": _OBS_MODES,
            "group_model": _GROUP_MODELS,
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise bad(name, f"must be one of {allowed}")
        ints = ("num_humans", "max_steps", "max_observed_humans", "predict_steps", "num_rushing")
        for name in ints + ("cost_predicted_steps", "num_human_agents"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise bad(name, "must be an int")
        for f in fields(self):  # types from the defaults: a string or bool where a number goes is refused
            value = getattr(self, f.name)
            default = f.default
            if value is None and f.name == "human_pref_speed_cap":
                continue
            if isinstance(default, bool) and not isinstance(value, bool):
                raise bad(f.name, "must be a bool")
            number = isinstance(value, (int, float)) and not isinstance(value, bool)
            if isinstance(default, float) and not number:
                raise bad(f.name, "must be a number")
            if isinstance(default, str) and not isinstance(value, str):
                raise bad(f.name, "must be a string")
            if isinstance(value, float) and not math.isfinite(value):
                raise bad(f.name, "must be finite")
        if self.human_pref_speed_cap is not None and (
            isinstance(self.human_pref_speed_cap, bool)
            or not isinstance(self.human_pref_speed_cap, (int, float))
        ):
            raise bad("human_pref_speed_cap", "must be a number or None")
        if not MIN_DT <= self.dt <= 1.0:
            raise bad("dt", f"must be in [{MIN_DT}, 1] s")
        for name in ("robot_v_pref", "human_v_pref_min", "human_v_pref_max", "rushing_speed"):
            if not getattr(self, name) <= MAX_SPEED:
                raise bad(name, f"must be <= {MAX_SPEED} m/s")
        if self.human_pref_speed_cap is not None and not self.human_pref_speed_cap <= MAX_SPEED:
            raise bad("human_pref_speed_cap", f"must be in (0, {MAX_SPEED}] m/s or None")
        for name in ("robot_radius", "human_radius_min", "human_radius_max"):
            if not getattr(self, name) <= MAX_RADIUS:
                raise bad(name, f"must be <= {MAX_RADIUS} m")
        if not self.sensor_range > 0:
            raise bad("sensor_range", f"must be in (0, {MAX_LENGTH}] m")
        for name in (
            "sensor_range", "arena_half_width", "circle_radius", "square_width", "robot_min_start_goal",
            "neighbor_dist_min", "neighbor_dist_max", "time_horizon", "time_horizon_obst", "padding_value",
            "goal_change_interval",
        ):  # fmt: skip
            if not abs(getattr(self, name)) <= MAX_LENGTH:
                raise bad(name, f"must be <= {MAX_LENGTH}")
        if not self.num_humans <= MAX_HUMANS:
            raise bad("num_humans", f"must be in [0, {MAX_HUMANS}]")
        if not self.max_steps <= 10**7:
            raise bad("max_steps", "must be in [1, 10^7]")
        if not self.max_observed_humans <= MAX_HUMANS or not self.predict_steps <= 100:
            raise bad(
                "max_observed_humans" if self.max_observed_humans > MAX_HUMANS else "predict_steps",
                f"must be <= {MAX_HUMANS if self.max_observed_humans > MAX_HUMANS else 100}",
            )
        object.__setattr__(self, "obstacles", _normalise_obstacles(self.obstacles))
        if not 0.0 <= self.density <= 1.0:
            raise bad("density", "must be in [0, 1] people/m^2 (too dense to place people above 1)")
        if self.num_humans < 0:
            raise bad("num_humans", "must be >= 0")
        if self.dt <= 0:
            raise bad("dt", "must be > 0")
        if self.max_steps < 1:
            raise bad("max_steps", "must be >= 1")
        positive = (
            "robot_radius",
            "robot_v_pref",
            "human_radius_min",
            "human_v_pref_min",
            "neighbor_dist_min",
            "time_horizon",
            "time_horizon_obst",
            "arena_half_width",
            "circle_radius",
            "square_width",
            "rushing_speed",
        )
        for name in positive:
            if getattr(self, name) <= 0:
                raise bad(name, "must be > 0")
        nonnegative = (
            "sensor_range",
            "safety_space",
            "group_safety_space",
            "spawn_clearance",
            "dense_gap",
            "goal_change_interval",
            "goal_change_noise",
            "group_gain",
            "group_spacing",
            "group_respawn_dist",
            "cost_comfort",
            "cost_factor",
            "danger_distance",
            "potential_factor",
            "discomfort_factor",
            "robot_min_start_goal",
        )
        for name in nonnegative:
            if getattr(self, name) < 0:
                raise bad(name, "must be >= 0")
        for lo, hi in (
            ("human_radius_min", "human_radius_max"),
            ("human_v_pref_min", "human_v_pref_max"),
            ("neighbor_dist_min", "neighbor_dist_max"),
        ):
            if getattr(self, hi) < getattr(self, lo):
                raise bad(hi, f"must be >= {lo} ({getattr(self, lo)})")
        if self.human_pref_speed_cap is not None and self.human_pref_speed_cap <= 0:
            raise bad("human_pref_speed_cap", "must be > 0 or None")
        if not 0.0 < self.collaboration <= 1.0:
            raise bad("collaboration", "must be in (0, 1]")
        if not 0.0 <= self.goal_change_prob <= 1.0:
            raise bad("goal_change_prob", "must be in [0, 1]")
        if not 0.0 < self.aci_alpha < 1.0:
            raise bad("aci_alpha", "must be in (0, 1)")
        if self.max_observed_humans < 1:
            raise bad("max_observed_humans", "must be >= 1")
        if self.predict_steps < 1:
            raise bad("predict_steps", "must be >= 1")
        if not 0 <= self.cost_predicted_steps <= self.predict_steps:
            raise bad("cost_predicted_steps", f"must be in [0, predict_steps={self.predict_steps}]")
        if not 0 <= self.num_rushing <= self.num_humans:
            raise bad("num_rushing", f"must be in [0, num_humans={self.num_humans}]")
        if not 0 <= self.num_human_agents <= self.num_humans:
            raise bad("num_human_agents", f"must be in [0, num_humans={self.num_humans}]")
        if self.groups and self.num_humans == 1:
            raise bad("num_humans", "must be 0 or >= 2 with groups=True")
        if self.groups and self.group_model == "orca" and self.human_model != "orca":
            raise bad("human_model", "must be 'orca' with groups=True and group_model='orca'")
        if self.group_model == "moussaid" and self.human_model != "sf":
            raise bad(
                "human_model", "must be 'sf' with group_model='moussaid' (social force + Moussaid terms)"
            )
        if self.groups and self.layout != "circle":
            raise bad("groups", "is only defined for layout='circle'")
        if self.layout == "dense":
            if self.num_humans != round(DENSE_AREA * self.density):
                raise bad(
                    "num_humans", f"must equal round(64 * density) = {round(DENSE_AREA * self.density)}"
                )
            # Area check: humans (inflated by half the gap) must not cover more than ~50 % of Q, beyond which
            # rejection sampling stalls (random close packing of discs is ~55 %).
            cover = (
                self.num_humans * math.pi * (self.human_radius_max + 0.5 * self.dense_gap) ** 2 / DENSE_AREA
            )
            if cover > 0.5:
                raise bad(
                    "density", f"is too high to place people: discs would cover {cover:.0%} of the region"
                )
        if self.layout != "dense" and self.robot_min_start_goal > 2 * self.arena_half_width:
            # Start and goal are drawn in a square of side 2a; beyond d = 2a a draw fits too rarely (< 2.5 %
            # at d = 2a, 0.15 % at 2.4a, none past 2√2 a) for the sampler's tries.
            raise bad(
                "robot_min_start_goal",
                f"must be <= 2 * arena_half_width = {2 * self.arena_half_width:g} m (the side of the square "
                "start and goal are drawn in)",
            )
        if self.layout == "circle" and 2 * self.robot_radius >= self.circle_radius:
            raise bad("robot_radius", f"must be below circle_radius / 2 = {self.circle_radius / 2:g} m")
        if self.layout == "square" and 2 * self.robot_radius >= self.square_width / 2:
            raise bad("robot_radius", f"must be below square_width / 4 = {self.square_width / 4:g} m")
        if self.layout == "circle" and self.num_humans > 0:
            # Spawn capacity on the circle: 2N discs (each start and its antipodal goal) in the band the
            # start noise sweeps around the circle; the sampler's redraws stall as the cover nears jamming.
            disc = math.pi * (self.human_radius_max + 0.5 * self.spawn_clearance) ** 2
            cover = 2 * self.num_humans * disc / (16 * self.circle_radius + 4)
            if cover > MAX_CIRCLE_COVER:
                most = math.floor(MAX_CIRCLE_COVER * (16 * self.circle_radius + 4) / (2 * disc))
                raise bad(
                    "num_humans",
                    f"is too many to place on the crossing circle: at most {most} with circle_radius, "
                    "human_radius_max and spawn_clearance as set (starts and goals would cover "
                    f"{cover:.0%} of the spawn band, limit {MAX_CIRCLE_COVER:.0%})",
                )

    # --- derived --------------------------------------------------------------------------------------
    @property
    def obs_steps(self) -> int:
        """K used in the observation: ``predict_steps``, or 0 with ``predictor="none"``."""
        return 0 if self.predictor == "none" else self.predict_steps

    @property
    def flat_size(self) -> int:
        """Length of the flat observation: 10 + N_o (3K + 3) (370 by default)."""
        return 10 + self.max_observed_humans * (3 * self.obs_steps + 3)

    @property
    def human_speed_bound(self) -> float:
        """Fastest preferred speed a human can get [m/s] (the human agents' action bound)."""
        return max(self.human_v_pref_max, self.rushing_speed if self.num_rushing else 0.0)

    @property
    def goal_change_period(self) -> int:
        """Goal-change period in steps (0 = never)."""
        if self.goal_change_interval <= 0:
            return 0
        return max(1, round(self.goal_change_interval / self.dt))

    def to_dict(self) -> dict[str, Any]:
        """Plain ``dict`` of the fields (round-trips through ``CrowdConfig(**d)``)."""
        return asdict(self)

    def replace(self, **overrides: Any) -> CrowdConfig:
        """Copy with ``overrides`` applied (validated)."""
        return replace(self, **overrides)

    @classmethod
    def preset(cls, scenario: str = "default", **overrides: Any) -> CrowdConfig:
        """Config of a named scenario, with ``overrides`` applied on top.

        * ``"default"`` – 20 ORCA humans, circle crossing (Table I, in distribution).
        * ``"rushing"`` – 16 ORCA humans + 4 rushing humans (2 m/s, uncapped, no yielding; our definition).
        * ``"social_force"`` – 20 humans with the CrowdNav social-force model (A = 2, B = 1, KI = 1).
        * ``"groups"`` – ORCA humans in cohesive groups of 2–4 (our definition,
          :mod:`crowdgrid.agents.groups`).
        * ``"square"`` – CrowdNav square crossing, W = 10 m.
        * ``"dense"`` – round(64 ρ) humans wandering in [-4, 4]^2 (ρ = ``density``, default 0.5), fixed radius
          0.3 m, ORCA safety space 0.05 m, robot (-3, 0) → (3, 0), humans see the robot, no goal changes.

        ``max_cycles`` is accepted as an alias of ``max_steps``. Unknown keywords raise ``ValueError``.
        """
        if scenario not in SCENARIOS:
            raise ValueError(f"scenario must be one of {SCENARIOS}, got {scenario!r}")
        overrides = apply_max_cycles(dict(overrides))
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"unknown CrowdConfig field(s) {unknown}")
        base: dict[str, Any] = {"scenario": scenario}
        if scenario == "rushing":
            n = overrides.get("num_humans", 20)
            base["num_rushing"] = round(0.2 * n)
        elif scenario == "social_force":
            base["human_model"] = "sf"
        elif scenario == "groups":
            base["groups"] = True
        elif scenario == "square":
            base["layout"] = "square"
        elif scenario == "dense":
            density = overrides.get("density", 0.5)
            base.update(
                layout="dense",
                density=density,
                human_radius_min=0.3,
                human_radius_max=0.3,
                safety_space=0.05,
                robot_visible=True,
                goal_change_interval=0.0,
            )
            if isinstance(density, (int, float)) and not isinstance(density, bool) and math.isfinite(density):
                base["num_humans"] = round(DENSE_AREA * float(density))
        base.update(overrides)
        return cls(**base)
