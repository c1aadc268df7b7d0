"""The transport to a board: the protocol's codec (:mod:`~host.link.protocol`), the client
(:mod:`~host.link.client`), the port owner's socket (:mod:`~host.link.server_port`) and the lockstep port
onto a simulated board (:mod:`~host.link.lockstep`).  Procedures on a board are in host.procedures, file
formats in host.files.
"""
