"""The log: MCAP run logs, written (:mod:`.writer`, :mod:`.mcap_writer`) and read (:mod:`.reader`).

Owns the one MCAP format of the project: the channels' ros2msg schemas (:mod:`.schemas`), their CDR
encoding (:mod:`.cdr`) and the /can frame channel (:mod:`.frames`). Fields are written and read by
name through each channel's schema.

May import: nothing of the project but cosim.errors and fmu_export.sample_layout (the one per-sample layout,
which /plant stores in the FMU's own order); it is the bottom room of cosim/.
"""
