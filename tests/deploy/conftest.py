"""Fixtures of the deployment tests: the Compose v2 CLI, the offline images, a running stack.

The images are built by `lbd images build` from here, not by a CI script: the build is skipped
when images with the same content hash exist (seconds), so the tests that need them own their
setup and run alone too (`pytest tests/deploy`). Tests with the ``docker`` marker get an engine
from the root conftest; a missing Compose CLI is a skip outside CI and a failure in it.

``LBD_TEST_IMAGE_SOURCE=HEAD`` builds the images from a commit instead of the working tree (in a
working tree shared with others, their half-done edits would otherwise go into the image).
"""

from __future__ import annotations

import json
import os
import subprocess

import pytest
from deploy_support import compose_cli, in_ci, lbd


@pytest.fixture(scope="session")
def compose() -> list[str]:
    cli = compose_cli()
    if cli is None:
        message = "docker compose (v2) is not installed: deploy/install-compose.sh"
        if in_ci():
            pytest.fail(message, pytrace=False)
        pytest.skip(message)
    return cli


@pytest.fixture(scope="session")
def deploy_images() -> dict[str, dict[str, object]]:
    """The app, postgres and redis images, built offline unless built already (by hash)."""
    source = os.environ.get("LBD_TEST_IMAGE_SOURCE")
    proc = lbd("images", "build", "--json", *(["--source", source] if source else []))
    if proc.returncode != 0:
        pytest.fail(f"lbd images build failed:\n{proc.stdout}\n{proc.stderr}", pytrace=False)
    states = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    return {str(s["name"]): s for s in states}


@pytest.fixture(scope="session")
def runner_image() -> str:
    """The controller runner image the workers start (`lbd runner build`, cached by its pins)."""
    proc = subprocess.run(
        ["docker", "image", "inspect", "lbd-runner:current"], capture_output=True, check=False
    )
    if proc.returncode != 0:
        built = lbd("runner", "build", timeout=1200)
        if built.returncode != 0:
            pytest.fail(f"lbd runner build failed:\n{built.stdout}\n{built.stderr}", pytrace=False)
    return "lbd-runner:current"
