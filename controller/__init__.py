"""controller/: the foundation actuator controller, a separate process: f_c = sat(gamma * u_yf^3) after N
samples (Eq. 10), with a watchdog and a failsafe.

Owns: the control law and its limits (:mod:`.law`: one record per run, :class:`~controller.law.ControlLaw`,
and the law's command-line options), the controller's whole command line as one table (:mod:`.options`,
also used by the master to launch it), the I/O-free state machine (:mod:`.core`, :mod:`.watchdog`,
:mod:`.stats`), the bus loop (:mod:`.process`), the process lifetime (:mod:`.lifecycle`, :mod:`.launch`) and
``rotor-cosim controller`` (:mod:`.cli`).

May import: buscontract/ only (tests/test_architecture.py); it knows the DBC and nothing of the plant, so it
could be deployed alone.
"""
