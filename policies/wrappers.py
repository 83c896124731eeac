"""RLlib wrappers for our PettingZoo envs, fixing the two bugs of ``ray.rllib.env.wrappers.pettingzoo_env``.

Both upstream wrappers call ``env.render(self.render_mode)``, which raises
``TypeError`` since PettingZoo 1.22 (upstream PRs #34696 and #39431 were never merged), and
``PettingZooEnv.reset()`` drops the reset infos (returns ``{}``), which would lose ``infos[agent]["cost"]``
and ``action_mask`` at reset. Use only these subclasses.
"""

from __future__ import annotations

from typing import Any

from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv, PettingZooEnv

__all__ = ["CrowdgridAECEnv", "CrowdgridParallelEnv"]


class CrowdgridParallelEnv(ParallelPettingZooEnv):
    """``ParallelPettingZooEnv`` whose ``render()`` takes no argument (PettingZoo ≥ 1.22 API)."""

    def render(self) -> Any:
        return self.par_env.render()


class CrowdgridAECEnv(PettingZooEnv):
    """``PettingZooEnv`` (AEC) with a working ``render()`` and the reset infos kept."""

    def render(self) -> Any:
        return self.env.render()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, _ = super().reset(seed=seed, options=options)
        return obs, {a: self.env.infos[a] for a in obs}
