"""Procedures on a board, each a sequence of commands over a :class:`host.link.client.Client`: a logged
session and a flash of parameters (:mod:`~host.procedures.session`), a supervised run
(:mod:`~host.procedures.supervise`), an identification experiment (:mod:`~host.procedures.excite`), the
calibration (:mod:`~host.procedures.calibrate`) and the firmware upload (:mod:`~host.procedures.upload`).
"""
