"""Runs untrusted controllers: runner backends, the 2021 wire protocol, the episode harness, the runner image.

Entry points: :func:`sandbox.evaluate.evaluate_robo` (the worker and ``lbd score robo``),
:func:`sandbox.submission.inspect_upload` / :func:`sandbox.submission.unpack` (the server at upload
and the worker), :func:`sandbox.image.build.build_runner_image` (``lbd runner build``).
Modules: ``protocol`` (bytes of the 2021 protocol), ``channel`` (the non-blocking ZeroMQ transport),
``harness`` (episodes, budgets applied, parallel jobs), ``jobs`` (worker processes), ``budgets``,
``submission`` (the ROBO layouts), ``archive`` (the zip safety of every upload, ROBO and CHEM),
``chem_upload`` (the one CSV of a CHEM zip), ``images`` (runner profiles, runtimes, the image
policy and the organizer's allowlist), ``image`` (building and importing runner images),
``runners`` (docker, local, reaper), ``wrapper`` (our controller-side wrapper), ``verdicts``.
"""

import simulators as _simulators  # noqa: F401  pins the BLAS kernel before any module here loads numpy
