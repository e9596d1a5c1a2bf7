"""The log: MCAP run logs, written (:mod:`.writer`, :mod:`.mcap_writer`) and read (:mod:`.reader`).

Owns the one MCAP format of the project: the channels' ros2msg schemas (:mod:`.schemas`), their CDR
encoding (:mod:`.cdr`) and the /can frame channel (:mod:`.frames`). Fields are written and read by
name through each channel's schema.

May import: nothing of the project but cosim.errors (it is the bottom room of cosim/).
"""
