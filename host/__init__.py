"""Host bench for the Arduino Mega 2560 inverted-pendulum rig.

State order everywhere: (x, xdot, theta, thetadot), SI units, u = -K x,
theta = 0 upright and positive leaning towards +x, u positive pushes the cart
towards +x.  Papers that use another order are converted at the edge
(see host.model.plant).
"""

__version__ = "0.1.0"

STATE_ORDER = ("x", "xdot", "theta", "thetadot")
