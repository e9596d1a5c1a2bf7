"""The log: MCAP run logs, written (:mod:`.writer`, :mod:`.mcap_writer`, :mod:`.mcap_sink`) and read
(:mod:`.reader`, :mod:`.digest`), and recovered when cut short (:mod:`.recover`).

Owns the one MCAP format of the project: the channels' ros2msg schemas (:mod:`.schemas`), their CDR
encoding (:mod:`.cdr`) and the /can frame channel (:mod:`.frames`). Fields are written and read by
name through each channel's schema.

The file: header, metadata and attachments, then zstd-compressed chunks (level 3), each followed by its
message indexes, then the summary (schemas, channels, statistics, chunk/metadata/attachment indexes)
and the footer: what the ``mcap`` package, mcap-ros2-support and Foxglove read. A chunk closes after
0.5 s of simulated time (or 4 MB, or 1 s of wall time); a background thread compresses and writes it,
so the loop only appends messages. A writer killed at any moment loses the open chunk and any chunk the
thread had not written yet (about 0.5 s, at most about 1 s, of simulated time): the reader salvages
the rest, and :func:`.recover.recover_log` copies every complete chunk into a new complete file (never
over its input). A write that fails raises :class:`.writer.LogWriteError` once and leaves the file
readable up to its last complete chunk.

May import: nothing of the project but cosim.errors and fmu_export.sample_layout (the one per-sample layout,
which /plant stores in the FMU's own order); it is the bottom room of cosim/.
"""
