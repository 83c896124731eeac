"""Continuous crowd navigation: one holonomic robot among simulated humans (CrowdNav++ / GenSafeNav setting).

Importing this package registers every crowdgrid env ID with Gymnasium and PettingZoo (see
:mod:`crowdgrid.envs.registry`); it imports no Ray or torch and compiles nothing.
"""

from crowdgrid.envs.config import SCENARIOS, CrowdConfig
from crowdgrid.envs.registry import ENV_SPECS, get_spec, register_all

register_all()

__all__ = ["ENV_SPECS", "SCENARIOS", "CrowdConfig", "get_spec", "register_all"]
