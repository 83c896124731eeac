"""RLlib stack: RLModules, PPO-Lagrangian, training / evaluation / sweep entry points, the ``crowdgrid`` CLI.

The only crowdgrid package that imports Ray and torch (lazily, inside its submodules).
"""
