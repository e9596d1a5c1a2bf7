"""cosim/: the orchestration above the physics -- processes, time, logging, commands.

Rooms, lowest first:
- :mod:`cosim.errors`: the one error family (bad input exits 2, a run that could not be done exits 1).
- :mod:`cosim.log`: the MCAP run log (writer, reader, schemas, CDR, the /can frame log).
- :mod:`cosim.conformance`: ``check-controller``'s checks and the stdio bridge (on buscontract/).
- :mod:`cosim.run`: one run -- set-up, plan, exchange, loop, summary, executors.
- :mod:`cosim.sweep` (many runs) and :mod:`cosim.replay` (a log read back, the controller re-driven).
- :mod:`cosim.cli`: the thin ``rotor-cosim`` subcommands; the only room that draws figures (reports/).

A room imports only rooms below it; tests/test_architecture.py holds the contract.
"""
