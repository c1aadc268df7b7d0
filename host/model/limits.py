"""The limits a model file does not state: the rig's (host/model/data/seed002.toml [limits]).

One home for the rail half-travel, the pendulum's mechanical window and the actuator limit wherever a
model says nothing; a test keeps them equal to seed002.toml's.
"""

DEFAULT_LIMITS = {"u_max": 30.0, "x_max": 0.46, "theta_max": 0.354}
