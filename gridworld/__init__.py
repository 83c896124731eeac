"""Construction-site grid world (CONCERT collaborative transport): robot, A* human, waypoint obstacle.

Importing this package registers every crowdgrid env ID with Gymnasium and PettingZoo.
"""

from crowdgrid.envs.registry import register_all

register_all()
