# rotor-cosim: the two quick-start commands are `make run` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: run test test-all test-vcan lint bench clean

# the compiled frame path (buscontract._fastpath) is built by setup.py from these at `pip install -e .`
FASTPATH_SRC := setup.py $(wildcard buscontract/fast/*.c buscontract/fast/*.h) \
	buscontract/c/e2e_p5.c buscontract/c/rotor_dbc.c buscontract/c/rotor_frames.c buscontract/c/rotor_contract.h

$(STAMP): pyproject.toml $(FASTPATH_SRC)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[dev,sweep]"
	$(BIN)/python -m buscontract.fastpath
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/rotor-cosim run

# one BLAS thread: the many small factorizations are faster without thread hand-offs on 2 shared cores
test: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -m pytest -m "not slow" -q

test-all: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -m pytest -q

# real SocketCAN: boots this machine's kernel with vcan under qemu (installs what it needs as root)
test-vcan: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(BIN)/python tools/vcan/run_vcan.py

lint: $(STAMP)
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) build *.egg-info buscontract/_fastpath*.so

# bring your own controller: the C example (needs only gcc) and its codec, regenerated from rotor.dbc
.PHONY: c-controller c-codec
c-controller:
	$(MAKE) -C examples/c_controller

c-codec: $(STAMP)
	$(BIN)/python -m buscontract.c.generate
