"""Pure numerics of the competitions: CHEM reaction networks, ROBO arms, their losses, the bundle loader.

Importing this package pins the BLAS kernel (:mod:`simulators.blas`) before numpy can load, so
every score is computed with the project's numerics whatever the caller's environment says.
"""

from simulators import blas as _blas

_blas.pin()
