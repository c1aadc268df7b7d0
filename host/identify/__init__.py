"""System identification from the firmware's experiments (docs/identification.md).

:mod:`experiments` cuts telemetry logs into fall tests, excitations and closed-loop runs; :mod:`fit` fits the
pendulum (fall tests) and the actuator (excitations, force or vfd); :mod:`build` writes what was determined
into a model; :mod:`validate` replays a closed-loop log through a model.  A layer beside analysis and design:
it imports the model and the log reader, never the command line.
"""
