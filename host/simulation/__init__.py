"""What stands in for the world around a simulated board: the simulated person at the rig and the lockstep
serial port (:mod:`host.simulation.person`).  The simulated board itself is :mod:`host.sim_plant`.
"""
