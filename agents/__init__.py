"""Scripted behaviour models (ORCA, social force, A* human, waypoint obstacle) and baseline robot planners."""
