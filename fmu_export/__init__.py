"""fmu_export/: the plant as an FMI 2.0 co-simulation FMU, generated from plant/'s assembled model.

Owns: the FMU's variables and value references (:mod:`.variables`, one table), the per-sample layout of
its outputs (:mod:`.sample_layout`, also the /plant channel's), the modal reduction and C data it ships
(:mod:`.modal`), the build (:mod:`.build`: one fixed C shell in ``c/`` plus generated headers, sources
kept in the FMU so ``fmpy compile`` rebuilds it), the Python reference stepper (:mod:`.stepper`) and the
``build-fmu`` command (:mod:`.cli`).

May import: plant/ only (tests/test_architecture.py).
"""
