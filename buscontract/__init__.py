"""buscontract/: the bus contract both sides import -- the DBC, its codec, E2E protection, the endpoints, the
embedded bus.

Owns: ``rotor.dbc`` and its typed view (:mod:`.spec`, :mod:`.messages`), the codec (:mod:`.codec`,
:mod:`.bitlayout`; a generated C codec in ``c/``), AUTOSAR E2E profile 5 (:mod:`.e2e`), the master's and
the controller's endpoints (:mod:`.endpoint`: sessions, heartbeat, receive checks), the wire-time check
(:mod:`.wiretime`), bus selection (:mod:`.busconfig`), and the hub-less embedded bus ``rotorbus``
(:mod:`.rotorbus`, :mod:`.ring`, :mod:`.paths`; a python-can interface plugin).

May import: nothing of the project (tests/test_architecture.py): a controller can be deployed with this
package alone.
"""
