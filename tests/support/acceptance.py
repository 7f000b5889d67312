"""The 2021 CHEM acceptance figures at full precision, and the bits we compute under the pin.

ACCEPTANCE.md gives Ajoo's final score as 0.08900573360205216. Those are the bits of OpenBLAS's
AVX-512 (SkylakeX) kernel; every other x86-64 kernel, the pinned Haswell one (simulators.blas)
among them, gives 0.08900573360205208: 8e-17 lower, far inside ACCEPTANCE.md's tolerance of 1e-9.
tests/simulators/chem/test_chem_numerics_pin.py computes both (SkylakeX where the CPU has
AVX-512) and checks that the kernel is the whole difference; BENCHMARKS.md says the same.
The zero controller's final score has the same bits under every kernel.
"""

from __future__ import annotations

from typing import Final

#: ACCEPTANCE.md, "CHEM"
AJOO_FINAL_ACCEPTANCE: Final = 0.08900573360205216
ZERO_FINAL_ACCEPTANCE: Final = 0.9686040341278025
#: what lbd-eval computes with the pinned (Haswell) kernel
AJOO_FINAL_PINNED: Final = 0.08900573360205208
AJOO_VALIDATION_PINNED: Final = 0.08414334903617421
