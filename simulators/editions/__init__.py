"""New editions of a competition: ``lbd bundle new`` (the generator) and ``lbd bundle check``.

The recipes follow ``bundles/lbd2021/SPEC.md`` wherever it says how 2021 was made (the 2021 seed
formulas, draws, targets, noise, inverse kinematics, the oracle LQR of SPEC.md 2.11) and document
their own choice where it does not (``docs/bundle-format.md``, "How an edition is generated").
Every random number comes from a named, seeded stream (:mod:`simulators.editions.seeds`), so one
seed gives one bundle, byte for byte.
"""
