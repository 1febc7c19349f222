"""The checks of a student's course files, one module per course file.

`linear` (``create_linear_system``, block by block against GTSAM), `nonlinear` (every
function at probe states), `solvers` (each method's ``x`` and factor), `isolation` (does a
function depend only on its arguments), `end_to_end` (the student's own pipeline), with
`blocks` (per-measurement comparison), `script_globals` (supplying a script's globals) and
`common` (failed-call lines, number formatting) shared among them.
"""
