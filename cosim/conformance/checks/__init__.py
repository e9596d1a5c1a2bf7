"""The contract's checks, by topic; each module registers its checks with :func:`cosim.conformance.registry.check`."""
