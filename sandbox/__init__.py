"""Runs untrusted controllers: runner backends, the 2021 wire protocol, the episode harness, the runner image.

Entry points: :func:`sandbox.evaluate.evaluate_robo` (the worker and ``lbd score robo``),
:func:`sandbox.submission.inspect_upload` / :func:`sandbox.submission.unpack` (the server at upload
and the worker), :func:`sandbox.image.build.build_runner_image` (``lbd runner build``).
Modules: ``protocol`` (bytes of the 2021 protocol), ``channel`` (the non-blocking ZeroMQ transport),
``harness`` (the trajectories split over parallel jobs), ``controller_driver`` (one controller's
episodes, budgets applied), ``harness_outcome`` (what a run reports), ``priority`` (the harness
process's scheduling), ``jobs`` (worker processes), ``cores`` (the host's reserved cores),
``timing`` (own and platform time of an answer), ``budgets``, ``bundle_budgets`` (a bundle's
budgets checked), ``evaluate`` (one ROBO evaluation end to end), ``scratch`` (the worker's
private scratch directories), ``submission`` (the ROBO layouts), ``start_sh`` (reading a 2021
``start.sh``), ``controller_source`` (a bare ``controller.py`` checked), ``upload_dir``
(submissions that are directories on disk), ``archive`` (the zip safety of every upload, ROBO and
CHEM), ``chem_upload`` (the one CSV of a CHEM zip), ``images`` (runner profiles, runtimes, the
image policy and the organizer's allowlist), ``image`` (building and importing runner images),
``runners`` (docker, local, reaper, their names), ``wrapper`` (our controller-side wrapper),
``verdicts``.
"""

import simulators as _simulators  # noqa: F401  pins the BLAS kernel before any module here loads numpy
