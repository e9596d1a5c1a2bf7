"""Conformance: ``check-controller``'s checks of a controller on a bus, one per rule of docs/controller-contract.md.

Modules, one job each: :mod:`.spec` (what the controller was configured with), :mod:`.link` (the master side of
the bus on buscontract's PlantLink and Endpoint, every frame recorded in a :mod:`.trace`), :mod:`.reference` (the
command the contract expects), :mod:`.diagnose` (why a frame was dropped), :mod:`.registry` and :mod:`.checks`
(one function per rule), :mod:`.context` (what the checks share), :mod:`.runner` (runs them), :mod:`.report`
(text and JSON), :mod:`.launcher` (the controller process, its exit status and stderr), :mod:`.stdio_bridge`
(a controller on stdin/stdout onto any python-can bus), :mod:`.law_monitor` (the online law check of runs).

May import: buscontract/ and controller.law (the law the checks hold a controller to), cosim.errors, cosim.log.
"""
