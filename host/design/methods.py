"""The design methods' names (no numerics imported: the command line's parser lists them at every start).

``METHODS`` in the order `pendulum gains --method` offers them; ``CONTINUOUS`` the ones designed on the
continuous model and sampled afterwards (the rest are designed on the sampled model)."""

METHODS = ("dlqr", "lqr", "place", "ackermann", "bass-gura", "dplace")
CONTINUOUS = ("lqr", "place", "ackermann", "bass-gura")
