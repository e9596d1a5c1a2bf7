"""reports/: figures and written reports of every command.

Receives data (arrays, dicts, plant/'s result objects) and writes the figure files it is asked for; it
reads no log and no summary (cosim.replay reads them and hands the data over) and runs no simulation.

May import: plant/ only (tests/test_architecture.py); the commands in cosim.cli call it.
"""
