"""Numerical methods shared by the physics (``plant/``) and the master
(``cosim/``): the explicit Runge-Kutta tableaus and their stepper
(:mod:`.integrators`), which the plant's compiled kernels inline and the
master's model-exchange path runs over an FMU's derivatives.  It imports
nothing of the project."""
