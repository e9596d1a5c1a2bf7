"""Options of the continuation of periodic orbits (validated on construction)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .arclength import NewtonSettings
from .collocation import MAX_NCOL
from .driver import DriverSettings
from .options import check_choice, check_int, check_nonneg, check_positive

__all__ = ["DETECTABLE", "PeriodicOptions"]

DETECTABLE = ("LP", "PD", "NS", "BP")


@dataclass(frozen=True)
class PeriodicOptions:
    """Options of :func:`continue_periodic_orbits` and :func:`refine_periodic_orbit`.

    Steps are pseudo-arclengths in the norm ``sqrt(|x|_L2^2 + wT T^2 + wp p^2)``.
    ``hopf_amplitude``: size of the first cycle of a Hopf switch (default
    ``1e-3 * max(1, |x_H|_inf)``; set it to the scale of the states).
    ``floquet``: ``'all'``, ``'none'`` or ``k`` (ARPACK, ``k`` largest).
    ``linear_solver``: ``'condensed'`` (dense ``f_x``), ``'sparse'`` (one ``splu``)
    or ``'auto'`` (condensed for dense Jacobians, sparse for sparse ones).
    ``blas_threads``: OpenBLAS threads for the calling thread during the call
    (thread-local, restored afterwards; ``None`` leaves BLAS alone).  The default 1
    is much faster for the small collocation blocks.
    ``n_kinematic``: for a mechanical system ``x = (q, v)`` whose first ``n_kinematic`` equations
    are ``q' = K v`` with ``K`` constant, the condensed solver eliminates the position unknowns of
    every interval in closed form before the dense LUs (:mod:`.kinematic`; the same solution, about
    8x less LU work for ``n_kinematic = n/2``).  The structure is checked on every Jacobian.
    ``0``: a general system.
    """

    ntst: int = 40
    ncol: int = 4
    step: float = 0.05
    step_min: float = 1e-7
    step_max: float = 0.5
    max_steps: int = 100
    p_min: float = -np.inf
    p_max: float = np.inf
    max_amplitude: float = np.inf
    direction: int = 1
    hopf_amplitude: float | None = None
    rtol: float = 1e-9
    atol: float = 1e-12
    max_newton: int = 12
    newton: str = "chord"
    step_theta: float = 0.05
    adapt_every: int = 3
    floquet: str | int = "all"
    detect: tuple[str, ...] = ("LP", "PD", "NS")
    locate_tol: float = 1e-9
    max_locate_iter: int = 30
    weight_period: float = 1.0
    weight_parameter: float = 1.0
    linear_solver: str = "auto"
    store_orbits: bool = True
    fd_step: float = 1e-7
    blas_threads: int | None = 1
    n_kinematic: int = 0

    def __post_init__(self) -> None:
        check_int("ntst", self.ntst, 2)
        check_int("ncol", self.ncol, 1, MAX_NCOL)
        for name in ("step", "step_min", "step_max", "rtol", "atol", "locate_tol", "step_theta",
                     "weight_period", "weight_parameter", "fd_step"):
            check_positive(name, getattr(self, name))
        if not self.step_min <= self.step <= self.step_max:
            raise ValueError(
                f"step must lie in [step_min, step_max] = [{self.step_min}, {self.step_max}], "
                f"got {self.step}"
            )
        check_int("max_steps", self.max_steps, 0)
        if not self.p_min < self.p_max:
            raise ValueError(f"p_min must be < p_max, got [{self.p_min}, {self.p_max}]")
        check_choice("direction", self.direction, (1, -1))
        if self.hopf_amplitude is not None:
            check_positive("hopf_amplitude", self.hopf_amplitude)
        check_int("max_newton", self.max_newton, 1)
        check_choice("newton", self.newton, ("chord", "full"))
        check_int("adapt_every", self.adapt_every, 0)
        if not (self.floquet in ("all", "none") or (
                isinstance(self.floquet, int) and not isinstance(self.floquet, bool)
                and self.floquet >= 1)):
            raise ValueError(
                f"floquet must be 'all', 'none' or an integer >= 1, got {self.floquet!r}")
        for d in self.detect:
            check_choice("detect entries", d, DETECTABLE)
        check_int("max_locate_iter", self.max_locate_iter, 1)
        check_choice("linear_solver", self.linear_solver, ("auto", "condensed", "sparse"))
        if self.blas_threads is not None:
            check_int("blas_threads", self.blas_threads, 1)
        check_int("n_kinematic", self.n_kinematic, 0)
        check_nonneg("max_amplitude", self.max_amplitude)
        if self.max_amplitude == 0:
            raise ValueError("max_amplitude must be > 0 (inf: no bound)")


    def driver_settings(self) -> DriverSettings:
        """The driver's numerics: chord (or full) Newton on steps, damped full Newton with at least
        20 iterations on the first cycle and on a landing; locator tolerance relative to the step."""
        return DriverSettings(
            step=self.step, step_min=self.step_min, step_max=self.step_max, max_steps=self.max_steps,
            step_theta=self.step_theta, newton=NewtonSettings(self.max_newton, self.newton),
            anchored=NewtonSettings(max(self.max_newton, 20), "full", damped=True),
            locate_tol=self.locate_tol, max_locate_iter=self.max_locate_iter, locate_relative=True)
