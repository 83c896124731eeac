"""Crowd-navigation evaluation metrics: SR, CR, TR, NT, PL, ITR, SD, ρ̄ and the unsafe-run rate.

Definitions follow Yao et al., *Towards Generalizable Safety in Crowd Navigation via Conformal Uncertainty
Handling* (CoRL 2025, Tables I-II), which inherits them from CrowdNav++ (Liu et al., ICRA 2023); the crowd
density and the unsafe-run rate follow Trautman et al., *Robot Navigation in Dense Human Crowds: the Case for
Cooperation* (ICRA 2013, "IGP").

=============  ==============================================================================================
metric         definition (per episode → aggregate)
=============  ==============================================================================================
SR / CR / TR   share [%] of episodes ending in success / collision / truncation (timeout); they sum to 100.
NT [s]         mean of ``n·dt`` over **successful** episodes; the time limit if there are none.
PL [m]         mean over **all** episodes of the robot path length ``Σ_t ‖p_r(t+1) − p_r(t)‖``.
ITR [%]        per episode ``100 · (#intrusion steps) / n``, averaged over episodes. A step is an
               intrusion iff it is not the episode's last step (the reference scores the last step as its
               outcome: success / collision / timeout, never as "danger") and
               ``min_{h,k} ‖p_r(t) − p^GT_{h,k}(t)‖ < 0.6 m`` for k = 1..5, where ``p^GT`` are the
               ground-truth future human positions rolled out with the human model from the returned state
               (the env's ``sim.rollout_truth``). 0.6 m = r_r + a fixed 0.3 m human radius (the reference's).
SD [m]         mean of that minimum distance over all intrusion steps of all episodes, pooled.
ρ̄ [p/m²]       per episode, the average over its steps of ``#{h: ‖p_h − p_r‖ ≤ 2.52 m} / 20 m²`` (IGP's
               20 m² workspace is a disc of radius √(20/π) = 2.523 m); averaged over episodes.
unsafe [%]     IGP's measure: a run is unsafe if it collides, or if at some step a human has
               ``‖p_r − p_h‖ < 1.0 m`` while ``(p_r − p_h)·(v_r − v_h) ≤ 0`` (nobody is opening the gap, IGP's
               emergency-stop rule). Reported overall and per ρ̄ bin of 0.1 p/m².
unsafe steps   per episode ``100 · (#steps meeting that emergency-stop rule) / n``, averaged over episodes
[%]            (Student-t). The run-level rate saturates wherever near passes are routine (the 20-human
               circle crossing, dense crowds); the share of steps still ranks methods there.
=============  ==============================================================================================

All per-step quantities use the post-step (returned) state, step t = 1..n; the reset state only enters the
path length (as ``p_r(0)``). Every aggregate carries a 95 % confidence interval from
:mod:`crowdgrid.envs.stats`: Wilson intervals for the shares (SR, CR, TR, unsafe), Student-t / normal
intervals for the means (NT, PL, ITR, SD, ρ̄, unsafe steps). SD pools correlated steps within episodes, so
its interval is optimistic (as the pooled definition is).

Design: pure functions over arrays (:func:`future_min_distance`, :func:`local_density`,
:func:`emergency_steps`, :func:`path_length`, :func:`episode_record`), a small incremental
:class:`EpisodeRecorder` that applies them step by step with bounded memory, :func:`summarize` over a list of
:class:`EpisodeRecord`, and :func:`metrics_table` for markdown / CSV.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from crowdgrid.envs.stats import Estimate, format_table, mean_ci, proportion_ci

__all__ = [
    "DENSITY_AREA",
    "DENSITY_RADIUS",
    "ITR_THRESHOLD",
    "METRIC_COLUMNS",
    "OUTCOMES",
    "UNSAFE_DISTANCE",
    "EpisodeRecord",
    "EpisodeRecorder",
    "emergency_steps",
    "episode_record",
    "future_min_distance",
    "local_density",
    "metrics_table",
    "path_length",
    "summarize",
    "summary_row",
    "unsafe_by_density",
]

OUTCOMES = ("success", "collision", "timeout")
"""Episode outcomes; ``"timeout"`` is a truncation at the time limit."""
ITR_THRESHOLD = 0.6
"""Intrusion threshold [m]: robot radius 0.3 m + the reference's fixed 0.3 m human radius."""
DENSITY_AREA = 20.0
"""IGP's workspace area [m²] for the local crowd density."""
DENSITY_RADIUS = 2.52
"""Radius [m] of the disc of area ≈ 20 m² around the robot in which humans are counted (IGP's)."""
UNSAFE_DISTANCE = 1.0
"""IGP emergency-stop distance [m] (centre to centre)."""
METRIC_COLUMNS = ("SR", "CR", "TR", "NT", "PL", "ITR", "SD")
"""The paper's table columns, in order."""


# ----------------------------------------------------------------------------------------------------------
# Pure per-step functions (vectorised over any leading axes)
# ----------------------------------------------------------------------------------------------------------
def _active_mask(active: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
    if active is None:
        return np.ones(shape, dtype=bool)
    a = np.asarray(active, dtype=bool)
    if a.shape != shape:
        raise ValueError(f"human_active has shape {a.shape}, expected {shape}")
    return a


def future_min_distance(
    robot_position: np.ndarray, truth: np.ndarray, active: np.ndarray | None = None
) -> np.ndarray:
    """``min_{h,k} ‖p_r − p^GT_{h,k}‖`` [m] per step (``inf`` when no human is active).

    Args:
        robot_position: ``(..., 2)`` robot position [m] at the step.
        truth: ``(..., N, K, 2)`` ground-truth future human positions [m], k = 1..K.
        active: ``(..., N)`` bool, humans to include (default: all).

    Returns:
        ``(...)`` float64 minimum distance [m].
    """
    p = np.asarray(robot_position, dtype=np.float64)
    gt = np.asarray(truth, dtype=np.float64)
    if gt.ndim < 3 or gt.shape[-1] != 2 or gt.shape[:-3] != p.shape[:-1]:
        raise ValueError(f"truth has shape {gt.shape}, expected {p.shape[:-1] + ('N', 'K', 2)}")
    mask = _active_mask(active, gt.shape[:-2])
    if gt.shape[-2] == 0 or gt.shape[-3] == 0:
        return np.full(p.shape[:-1], np.inf)
    dist = np.linalg.norm(gt - p[..., None, None, :], axis=-1).min(axis=-1)  # (..., N)
    return np.where(mask, dist, np.inf).min(axis=-1)


def local_density(
    robot_position: np.ndarray,
    human_position: np.ndarray,
    active: np.ndarray | None = None,
    *,
    radius: float = DENSITY_RADIUS,
    area: float = DENSITY_AREA,
) -> np.ndarray:
    """IGP crowd density [p/m²]: ``#{h: ‖p_h − p_r‖ ≤ radius} / area`` per step.

    Args:
        robot_position: ``(..., 2)`` [m].
        human_position: ``(..., N, 2)`` [m].
        active: ``(..., N)`` bool, humans that exist (default: all).
        radius: counting radius [m] (2.52 m ≈ a 20 m² disc).
        area: normalising area [m²].
    """
    p = np.asarray(robot_position, dtype=np.float64)
    h = np.asarray(human_position, dtype=np.float64)
    mask = _active_mask(active, h.shape[:-1])
    inside = (np.linalg.norm(h - p[..., None, :], axis=-1) <= radius) & mask
    return inside.sum(axis=-1) / area


def emergency_steps(
    robot_position: np.ndarray,
    robot_velocity: np.ndarray,
    human_position: np.ndarray,
    human_velocity: np.ndarray,
    active: np.ndarray | None = None,
    *,
    distance: float = UNSAFE_DISTANCE,
) -> np.ndarray:
    """IGP emergency-stop condition per step: some human within ``distance`` with a non-opening gap.

    True iff ∃h: ``‖p_r − p_h‖ < distance`` and ``(p_r − p_h)·(v_r − v_h) ≤ 0``.

    Args:
        robot_position, robot_velocity: ``(..., 2)`` [m], [m/s].
        human_position, human_velocity: ``(..., N, 2)`` [m], [m/s].
        active: ``(..., N)`` bool (default: all).
        distance: centre-to-centre distance [m].
    """
    rp = np.asarray(robot_position, dtype=np.float64)[..., None, :]
    rv = np.asarray(robot_velocity, dtype=np.float64)[..., None, :]
    hp = np.asarray(human_position, dtype=np.float64)
    hv = np.asarray(human_velocity, dtype=np.float64)
    mask = _active_mask(active, hp.shape[:-1])
    rel = rp - hp
    close = np.linalg.norm(rel, axis=-1) < distance
    closing = np.einsum("...i,...i->...", rel, rv - hv) <= 0.0
    return (close & closing & mask).any(axis=-1)


@njit(cache=True)
def _density_emergency(rp, rv, hp, hv, radius, distance):  # pragma: no cover
    """(count within ``radius``, emergency flag) of one step: :func:`local_density` (times the area) and
    :func:`emergency_steps` for all humans active, in one pass with the same arithmetic."""
    count = 0
    emergency = False
    for h in range(hp.shape[0]):
        dx = hp[h, 0] - rp[0]
        dy = hp[h, 1] - rp[1]
        d = np.sqrt(dx * dx + dy * dy)
        if d <= radius:
            count += 1
        rx = rp[0] - hp[h, 0]
        ry = rp[1] - hp[h, 1]
        if np.sqrt(rx * rx + ry * ry) < distance and rx * (rv[0] - hv[h, 0]) + ry * (rv[1] - hv[h, 1]) <= 0.0:
            emergency = True
    return count, emergency


def path_length(robot_positions: np.ndarray) -> float:
    """``Σ_t ‖p_r(t+1) − p_r(t)‖`` [m] of a ``(n + 1, 2)`` trajectory (reset position first)."""
    p = np.asarray(robot_positions, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"robot_positions has shape {p.shape}, expected (n + 1, 2)")
    if p.shape[0] < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


# ----------------------------------------------------------------------------------------------------------
# Episode records
# ----------------------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class EpisodeRecord:
    """Everything the metrics need from one finished episode (small, picklable, YAML-friendly)."""

    outcome: str
    """``"success"``, ``"collision"`` or ``"timeout"``."""
    steps: int
    """Number of env steps n ≥ 1."""
    dt: float
    """Time step [s]."""
    time_limit: float
    """``max_steps · dt`` [s]; NT falls back to it when no episode succeeds."""
    path_length: float
    """Robot path length [m]."""
    intrusion_steps: int
    """Non-final steps with ``future_min_distance < 0.6 m`` (0 when ITR is unavailable)."""
    intrusion_distances: tuple[float, ...]
    """The minimum distance [m] at each intrusion step (for SD)."""
    itr_available: bool
    """Whether ground-truth future positions were supplied on every step (else ITR/SD are NaN)."""
    density: float
    """Episode-average IGP crowd density ρ̄ [p/m²] (NaN if no human positions were recorded)."""
    unsafe: bool
    """IGP unsafe run: a collision, or an emergency-stop step."""
    seed: int | None = None
    """The seed the episode was reset with, if known."""
    episode_return: float = math.nan
    """Undiscounted sum of rewards (NaN if not recorded)."""
    episode_cost: float = math.nan
    """Undiscounted sum of ``infos["cost"]`` (NaN if not recorded)."""
    emergency_steps: int | None = None
    """Steps meeting IGP's emergency-stop rule (``None`` if not recorded)."""

    def __post_init__(self) -> None:
        if self.outcome not in OUTCOMES:
            raise ValueError(f"outcome must be one of {OUTCOMES}, got {self.outcome!r}")
        if self.steps < 1:
            raise ValueError(f"steps must be >= 1, got {self.steps}")
        if not self.dt > 0:
            raise ValueError(f"dt must be > 0, got {self.dt}")

    @property
    def navigation_time(self) -> float:
        """``n · dt`` [s]."""
        return self.steps * self.dt

    @property
    def itr(self) -> float:
        """Intrusion time ratio of this episode [%] (NaN if unavailable)."""
        return 100.0 * self.intrusion_steps / self.steps if self.itr_available else math.nan

    @property
    def unsafe_step_share(self) -> float:
        """Share of this episode's steps meeting IGP's emergency-stop rule [%] (NaN if not recorded)."""
        return math.nan if self.emergency_steps is None else 100.0 * self.emergency_steps / self.steps


def episode_record(
    outcome: str,
    robot_positions: np.ndarray,
    dt: float,
    time_limit: float,
    *,
    min_future_distance: np.ndarray | None = None,
    density: np.ndarray | None = None,
    emergency: np.ndarray | None = None,
    rewards: np.ndarray | None = None,
    costs: np.ndarray | None = None,
    seed: int | None = None,
    itr_threshold: float = ITR_THRESHOLD,
) -> EpisodeRecord:
    """Build an :class:`EpisodeRecord` from per-step arrays (the pure core of :class:`EpisodeRecorder`).

    Args:
        outcome: ``"success"``, ``"collision"`` or ``"timeout"``.
        robot_positions: ``(n + 1, 2)`` robot positions [m], reset position first.
        dt: time step [s].
        time_limit: ``max_steps · dt`` [s].
        min_future_distance: ``(n,)`` :func:`future_min_distance` per step [m]; NaN entries (or ``None``)
            mark ITR as unavailable.
        density: ``(n,)`` :func:`local_density` per step [p/m²].
        emergency: ``(n,)`` bool, :func:`emergency_steps` per step.
        rewards, costs: ``(n,)`` per-step reward and cost.
        seed: the episode's reset seed.
        itr_threshold: intrusion threshold [m].
    """
    positions = np.asarray(robot_positions, dtype=np.float64)
    n = positions.shape[0] - 1 if positions.ndim == 2 else -1
    if n < 1:
        raise ValueError(f"robot_positions has shape {positions.shape}, expected (n + 1, 2) with n >= 1")

    def _per_step(name: str, x: np.ndarray | None, dtype: type) -> np.ndarray | None:
        if x is None:
            return None
        a = np.asarray(x, dtype=dtype)
        if a.shape != (n,):
            raise ValueError(f"{name} has shape {a.shape}, expected ({n},)")
        return a

    dmin = _per_step("min_future_distance", min_future_distance, np.float64)
    dens = _per_step("density", density, np.float64)
    emerg = _per_step("emergency", emergency, bool)
    rew = _per_step("rewards", rewards, np.float64)
    cst = _per_step("costs", costs, np.float64)

    itr_available = dmin is not None and not np.isnan(dmin).any()
    if itr_available:
        intruding = dmin[:-1] < itr_threshold  # the final step is scored as the outcome, never as danger
        distances = tuple(float(d) for d in dmin[:-1][intruding])
    else:
        distances = ()
    return EpisodeRecord(
        outcome=outcome,
        steps=n,
        dt=float(dt),
        time_limit=float(time_limit),
        path_length=path_length(positions),
        intrusion_steps=len(distances),
        intrusion_distances=distances,
        itr_available=bool(itr_available),
        density=float(dens.mean()) if dens is not None else math.nan,
        unsafe=bool(outcome == "collision" or (emerg is not None and emerg.any())),
        seed=seed,
        episode_return=float(rew.sum()) if rew is not None else math.nan,
        episode_cost=float(cst.sum()) if cst is not None else math.nan,
        emergency_steps=int(emerg.sum()) if emerg is not None else None,
    )


@dataclass(slots=True)
class EpisodeRecorder:
    """Accumulates one episode step by step and returns its :class:`EpisodeRecord`.

    Memory is O(n) scalars (no state arrays are kept). Usage::

        rec = EpisodeRecorder(dt=0.25, time_limit=50.0)
        rec.reset(view.robot_position, seed=seed)
        while running:
            ...
            rec.step(view.robot_position, view.robot_velocity, view.human_position, view.human_velocity,
                     truth=infos["robot_0"].get("truth"), reward=r, cost=infos["robot_0"]["cost"])
        record = rec.finish(outcome)
    """

    dt: float
    """Time step [s]."""
    time_limit: float
    """``max_steps · dt`` [s]."""
    itr_threshold: float = ITR_THRESHOLD
    """Intrusion threshold [m]."""
    _positions: list[np.ndarray] = field(default_factory=list)
    _dmin: list[float] = field(default_factory=list)
    _density: list[float] = field(default_factory=list)
    _emergency: list[bool] = field(default_factory=list)
    _rewards: list[float] = field(default_factory=list)
    _costs: list[float] = field(default_factory=list)
    _seed: int | None = None

    def __post_init__(self) -> None:
        if not self.dt > 0:
            raise ValueError(f"dt must be > 0, got {self.dt}")
        if not self.time_limit > 0:
            raise ValueError(f"time_limit must be > 0, got {self.time_limit}")

    def reset(self, robot_position: np.ndarray, seed: int | None = None) -> None:
        """Start a new episode at the robot's reset position [m]."""
        self._positions = [np.array(robot_position, dtype=np.float64).reshape(2)]
        self._dmin, self._density, self._emergency, self._rewards, self._costs = [], [], [], [], []
        self._seed = seed

    @property
    def steps(self) -> int:
        """Steps recorded so far."""
        return len(self._dmin)

    def step(
        self,
        robot_position: np.ndarray,
        robot_velocity: np.ndarray,
        human_position: np.ndarray,
        human_velocity: np.ndarray,
        human_active: np.ndarray | None = None,
        *,
        truth: np.ndarray | None = None,
        min_future_distance: float | None = None,
        reward: float = 0.0,
        cost: float = 0.0,
    ) -> None:
        """Record one post-step state.

        Args:
            robot_position, robot_velocity: ``(2,)`` [m], [m/s].
            human_position, human_velocity: ``(N, 2)`` [m], [m/s].
            human_active: ``(N,)`` bool, humans that exist (default: all).
            truth: ``(N, K, 2)`` ground-truth future human positions [m] (``None``: ITR unavailable).
            min_future_distance: the precomputed :func:`future_min_distance` [m] (the env's probe); used
                instead of ``truth`` when given.
            reward, cost: this step's reward and cost.
        """
        if not self._positions:
            raise ValueError("EpisodeRecorder.step called before reset")
        rp = np.asarray(robot_position, dtype=np.float64).reshape(2)
        self._positions.append(rp.copy())
        if min_future_distance is not None:
            self._dmin.append(float(min_future_distance))
        elif truth is not None:
            self._dmin.append(float(future_min_distance(rp, truth, human_active)))
        else:
            self._dmin.append(math.nan)
        if human_active is None and isinstance(human_position, np.ndarray) and human_position.ndim == 2:
            count, emergency = _density_emergency(
                rp,
                np.asarray(robot_velocity, dtype=np.float64).reshape(2),
                np.asarray(human_position, dtype=np.float64),
                np.asarray(human_velocity, dtype=np.float64),
                DENSITY_RADIUS,
                UNSAFE_DISTANCE,
            )
            self._density.append(count / DENSITY_AREA)
            self._emergency.append(bool(emergency))
        else:
            self._density.append(float(local_density(rp, human_position, human_active)))
            self._emergency.append(
                bool(emergency_steps(rp, robot_velocity, human_position, human_velocity, human_active))
            )
        self._rewards.append(float(reward))
        self._costs.append(float(cost))

    def finish(self, outcome: str) -> EpisodeRecord:
        """The finished episode's record (``outcome`` from the final step's event)."""
        if not self._dmin:
            raise ValueError("EpisodeRecorder.finish called before any step")
        return episode_record(
            outcome,
            np.stack(self._positions),
            self.dt,
            self.time_limit,
            min_future_distance=np.asarray(self._dmin),
            density=np.asarray(self._density),
            emergency=np.asarray(self._emergency),
            rewards=np.asarray(self._rewards),
            costs=np.asarray(self._costs),
            seed=self._seed,
            itr_threshold=self.itr_threshold,
        )


# ----------------------------------------------------------------------------------------------------------
# Aggregation and tables
# ----------------------------------------------------------------------------------------------------------
def _scaled(e: Estimate, scale: float) -> Estimate:
    return Estimate(e.mean * scale, e.low * scale, e.high * scale, e.n)


def summarize(records: Sequence[EpisodeRecord]) -> dict[str, Estimate]:
    """Aggregate episodes into the paper's metrics, each a 95 % :class:`Estimate` in table units.

    Keys: ``SR``, ``CR``, ``TR`` [%] (Wilson), ``NT`` [s], ``PL`` [m], ``ITR`` [%], ``SD`` [m] (t / normal),
    ``density`` ρ̄ [p/m²], ``unsafe`` [%] (Wilson), ``unsafe_steps`` [%] (t, over the episodes that recorded
    it; NaN if none did), ``return`` and ``cost`` (per-episode sums).
    ``n`` of each estimate is its sample count (episodes; successful episodes for NT; intrusion steps for SD).
    With no successful episode NT is the time limit with ``n = 0``; with no intrusion step SD is NaN.
    """
    if not records:
        raise ValueError("records is empty")
    n = len(records)
    outcomes = [r.outcome for r in records]
    out: dict[str, Estimate] = {}
    for key, outcome in zip(("SR", "CR", "TR"), OUTCOMES):
        out[key] = _scaled(proportion_ci(outcomes.count(outcome), n), 100.0)
    successes = [r.navigation_time for r in records if r.outcome == "success"]
    if successes:
        out["NT"] = mean_ci(successes)
    else:
        limit = max(r.time_limit for r in records)
        out["NT"] = Estimate(limit, limit, limit, 0)
    out["PL"] = mean_ci([r.path_length for r in records])
    out["ITR"] = mean_ci([r.itr for r in records])
    out["SD"] = mean_ci([d for r in records if r.itr_available for d in r.intrusion_distances])
    out["density"] = mean_ci([r.density for r in records])
    out["unsafe"] = _scaled(proportion_ci(sum(r.unsafe for r in records), n), 100.0)
    out["unsafe_steps"] = mean_ci([r.unsafe_step_share for r in records])
    out["return"] = mean_ci([r.episode_return for r in records])
    out["cost"] = mean_ci([r.episode_cost for r in records])
    return out


def unsafe_by_density(records: Sequence[EpisodeRecord], bin_width: float = 0.1) -> list[dict[str, object]]:
    """IGP's unsafe-run rate [%] per ρ̄ bin ``[k·w, (k+1)·w)``, one row per non-empty bin, ascending.

    Row keys: ``density`` (the bin as ``"lo-hi"``), ``runs`` (episodes in the bin), ``unsafe`` (Estimate, %).
    """
    if not bin_width > 0:
        raise ValueError(f"bin_width must be > 0, got {bin_width}")
    bins: dict[int, list[bool]] = {}
    for r in records:
        if math.isfinite(r.density):
            # the small epsilon keeps values like 0.3 (= 6/20) in their own bin despite float rounding
            bins.setdefault(int(math.floor(r.density / bin_width + 1e-9)), []).append(r.unsafe)
    rows: list[dict[str, object]] = []
    for k in sorted(bins):
        flags = bins[k]
        rows.append(
            {
                "density": f"{k * bin_width:.2f}-{(k + 1) * bin_width:.2f}",
                "runs": len(flags),
                "unsafe": _scaled(proportion_ci(sum(flags), len(flags)), 100.0),
            }
        )
    return rows


def summary_row(
    summary: Mapping[str, Estimate], columns: Sequence[str] = METRIC_COLUMNS, **labels: object
) -> dict[str, object]:
    """One table row: the ``labels`` (e.g. ``setting="in-dist."``, ``method="ORCA"``), then ``columns``."""
    row: dict[str, object] = dict(labels)
    for c in columns:
        row[c] = summary[c]
    return row


def metrics_table(rows: Sequence[Mapping[str, object]], fmt: str = "markdown") -> str:
    """Render rows (from :func:`summary_row`, or any dicts of labels / :class:`Estimate` / numbers).

    Markdown cells print ``mean ± half-width`` of the 95 % interval; CSV cells give ``name``, ``name_low``,
    ``name_high`` (via :func:`crowdgrid.envs.stats.format_table`). An NT without successful episodes (the
    time-limit fallback, ``n = 0``) prints as the bare time limit in markdown.
    """
    if fmt not in ("markdown", "csv"):
        raise ValueError(f"fmt must be 'markdown' or 'csv', got {fmt!r}")
    if fmt == "markdown":
        fixed = []
        for r in rows:
            d = dict(r)
            for k, v in d.items():
                if isinstance(v, Estimate) and v.n == 0 and math.isfinite(v.mean):
                    d[k] = f"{v.mean:.2f}"
            fixed.append(d)
        rows = fixed
    return format_table(rows, fmt=fmt)
