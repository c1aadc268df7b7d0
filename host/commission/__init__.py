"""Commissioning a rig: the guided procedure of ``pendulum commission`` and its experiment planner."""
