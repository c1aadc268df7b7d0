"""The port owner (``pendulum serve``): one process holds the board's port; command-line clients and the
browser dashboard share it (docs/dashboard.md)."""
