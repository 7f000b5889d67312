"""Track CHEM: the reaction-network simulator, the loss, the submission parser and the scorer.

Public entry points: :func:`simulators.chem.submission.parse_submission` (bytes -> controls) and
:func:`simulators.chem.scoring.score_controls` (controls -> phase score). The numerics follow
SPEC.md Part 1 of the bundle; the fast lockstep integrator is bit-identical to per-instance
``scipy.integrate.solve_ivp``.
"""
