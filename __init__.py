"""crowdgrid: PettingZoo environments for robot navigation among people, and their RLlib training stack.

Import the parts: ``crowdgrid.envs`` (continuous crowd), ``crowdgrid.gridworld`` (construction site),
``crowdgrid.agents`` (behaviour models), ``crowdgrid.policies`` (RLlib; needs the ``rllib`` extra). This
module imports nothing else.
"""

__version__ = "0.1.0"
"""The package version (the ``version`` of ``pyproject.toml``)."""
