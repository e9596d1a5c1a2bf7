"""The plant: the rotor-foundation model on fluid-film bearings (Sect. 2.1) and its center manifold reduction
(Sect. 2.2), in layers.

A module may import modules of its own layer or of a lower one, never of a higher one -- at module level
or inside a function -- and no imports form a circle (tests/test_plant_layers.py checks both). Lowest
first:

- 0 jets: ``jets`` (truncated Taylor series), ``units`` (rad/s and rpm, defined once); the ``continuation``
  package (generic pseudo-arclength, collocation and Floquet numerics) imports nothing of plant either.
- 1 reduction core: ``cmr`` (the invariance equation and the Hopf normal form, Eqs. 11-24, for any
  pencil and nonlinearity; series error estimates), ``lyapunov`` (an independent oracle for c1).
- 2 actuator: ``sampled_control`` (the zero-order hold and N-sample delay of the cubic force, Eq. 10,
  as a transfer on each monomial of the center manifold).
- 3 model: ``scenario_check``, ``layout``, ``scenario`` (the parameters), ``fem``, ``bearing``, ``model``
  (Eqs. 1-9), ``equilibrium`` (Eq. 2), ``linear`` (Eq. 4, eigenvalues, omega_w), ``stability``.
- 4 rotor reduction: ``rotor_cmr`` (the rotor's nonlinearity with the actuator, the reduction at a fixed
  order and its predicted cycles), ``operating_point`` (speed, equilibrium and memoized reductions).
- 5 adaptive order: ``cmr_convergence`` (the one loop that raises the order until the tracked
  quantity's estimated error meets its tolerance; the rotor's cycles at one speed).
- 6 studies: ``fold`` (the fold of cycles), ``cmr_study`` (onset, branch and fold around omega_w),
  ``gamma_design`` (gamma for a type change or an amplitude), ``design`` (the design map),
  ``transient`` (time integration), ``rotor_continuation`` (continuation of the cycles), ``paper_cases``
  (Figs. 3-8).
"""
