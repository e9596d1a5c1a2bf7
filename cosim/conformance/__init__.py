"""Conformance: ``check-controller``'s contract checks of a controller on a bus (:mod:`.checker`), and the
stdio bridge that puts a controller speaking struct canfd_frame on stdin/stdout onto any python-can bus
(:mod:`.stdio_bridge`).

May import: buscontract/ and controller.law (the law the checks hold a controller to), cosim.errors.
"""
