"""Build the compiled per-frame path, ``buscontract._fastpath``, at ``pip install [-e] .``.

Everything else about the package is in pyproject.toml. The extension is optional: where it cannot be
built (no C compiler, not Linux on x86-64) the install still succeeds and the bus uses its pure-Python
path (``buscontract.fastpath.unavailable()`` says why). Its C sources are the project's own: the ring,
frame and endpoint code in ``buscontract/fast`` and the codec generated from rotor.dbc in ``buscontract/c``.
"""

import platform

from setuptools import Extension, setup

CONTRACT_C = "buscontract/c"
SOURCES = [
    "buscontract/fast/module.c",
    "buscontract/fast/frame.c",
    "buscontract/fast/port.c",
    "buscontract/fast/link.c",
    f"{CONTRACT_C}/e2e_p5.c",
    f"{CONTRACT_C}/rotor_dbc.c",
    f"{CONTRACT_C}/rotor_frames.c",
]
# the C codec's flags (tests/_c_build.py): no fused multiply-add, so the doubles are the Python codec's
CFLAGS = ["-O2", "-Wall", "-Wextra", "-ffp-contract=off", "-fno-strict-aliasing"]

ext_modules = []
if platform.system() == "Linux" and platform.machine() in ("x86_64", "AMD64"):
    ext_modules.append(Extension(
        "buscontract._fastpath",
        sources=SOURCES,
        include_dirs=[CONTRACT_C, "buscontract/fast"],
        depends=["buscontract/fast/fastpath.h", f"{CONTRACT_C}/rotor_frames.h", f"{CONTRACT_C}/rotor_dbc.h",
                 f"{CONTRACT_C}/rotor_contract.h", f"{CONTRACT_C}/e2e_p5.h"],
        extra_compile_args=CFLAGS,
        libraries=["m"],
        optional=True,
    ))

setup(ext_modules=ext_modules)
