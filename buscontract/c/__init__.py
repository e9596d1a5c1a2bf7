"""C sources of the bus contract: E2E profile 5, and the codec generated from rotor.dbc."""
