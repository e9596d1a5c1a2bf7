"""The run: set-up, plan, exchange, loop, summary -- one co-simulation from its options to its report.

Owns: the run set-up and its validation (:mod:`.setup`), what is computed once before the loop
(:mod:`.plan`: operating point, reference cycle, start state, FMU), the controller exchange
(:mod:`.exchange`: over the bus or in-process), the one lock-step loop (:mod:`.loop`), the plant FMU
wrapper (:mod:`.plant_fmu`), fault injection on the bus (:mod:`.tapbus`), the summary
(:mod:`.summary`, :mod:`.report`) and the executors (:mod:`.executor` over the bus,
:mod:`.inprocess` in this process).

May import: plant/, fmu_export/, buscontract/, controller/ (its law and core), cosim.log, cosim.errors.
Never cosim.cli or reports/ (figures are drawn by the commands).
"""
