# Builds the example controller with gcc: `make` (binary in ./build), `make BUILD=/some/dir`.
# Needs only a C99 compiler and the Linux headers (SocketCAN); the codec in ../../buscontract/c is
# generated from rotor.dbc and committed, so no Python is needed to build.
ifeq ($(origin CC),default)
CC      := gcc
endif
BUILD   ?= build
CONTRACT := ../../buscontract/c
# -ffp-contract=off: no fused multiply-add, so the law gives the same doubles as the Python reference
CFLAGS  ?= -std=c99 -O2 -Wall -Wextra -Werror
override CFLAGS += -ffp-contract=off -I$(CONTRACT)
SOURCES := main.c ctrl_core.c can_io.c $(CONTRACT)/rotor_frames.c $(CONTRACT)/rotor_dbc.c $(CONTRACT)/e2e_p5.c
HEADERS := ctrl_core.h can_io.h $(CONTRACT)/rotor_frames.h $(CONTRACT)/rotor_dbc.h $(CONTRACT)/rotor_contract.h \
           $(CONTRACT)/e2e_p5.h

.PHONY: all clean
all: $(BUILD)/rotor_ctrl

$(BUILD)/rotor_ctrl: $(SOURCES) $(HEADERS)
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) $(SOURCES) -lm -o $@

clean:
	rm -rf build
