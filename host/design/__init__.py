"""The design behind ``pendulum gains``, one concept a module (:func:`host.gains.design` puts them together).

In the firmware's state order (x, xdot, theta, thetadot), SI units, u = -K x; arrays are normalised to
plain float ndarrays where they enter a function.  Lowest first (each imports only those above it)::

    methods          the design methods' names (for the command line, without the numerics)
    poles            reading, checking, sorting and reporting poles; the PBH controllability test
    state_feedback   the linear models a design works on (ZOH, the one-sample-delay augmentation) and K:
                     pole placement, LQR, Bryson's rule
    observer         the firmware's current estimator: the Kalman filter or placed poles (``Observer``)
    catch            the catch laws' gains from K
    record           the design record (``Design``)
    recovery         the nonlinear recovery / saturation check of a design on its model
    firmware_params  a design as the firmware's parameter values (the parameter file's contents)
"""
