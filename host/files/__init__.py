"""The host's file formats: telemetry logs (:mod:`host.files.logfile`), parameter files
(:mod:`host.files.paramfile`) and a log's plot (:mod:`host.files.plot`).

They read and write files only, never a board; a log's columns are the protocol's fields, so this package sits
just above the transport (host.link.protocol) and below every procedure that writes a log.
"""
