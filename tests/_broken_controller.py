"""``python tests/_broken_controller.py DEFECT[,DEFECT...]``: a broken fixture controller as a real process.

It runs tests/_conformance_fixtures.py's loop on the bus python-can's environment names (the checker's
``--controller`` sets CAN_INTERFACE/CAN_CHANNEL), ends on SIGTERM, PlantStatus STOP or a lost heartbeat
(exit code 1), and a crash shows as Python's traceback on stderr with exit status 1.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

sys.path[:0] = [str(Path(__file__).resolve().parent.parent), str(Path(__file__).resolve().parent)]

from _conformance_fixtures import make_loop  # noqa: E402

from buscontract.busconfig import open_bus  # noqa: E402
from controller.process import StopFlag  # noqa: E402


def main(argv: list[str]) -> int:
    defects = tuple(d for d in (argv[0] if argv else "").split(",") if d)
    stop = StopFlag()
    stop.install()
    os.environ["ROTORBUS_FRAME_PATH"] = "python"  # the defects live in Python code (the compiled path skips them)
    bus = open_bus()
    try:
        loop = make_loop(defects, bus, stop=stop, log=lambda line: print(f"controller: {line}", file=sys.stderr))
        loop.run()
    finally:
        bus.shutdown()
    if stop.failure:
        print(f"broken controller: {stop.reason}", file=sys.stderr)
    return 1 if stop.failure else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
