"""Start-up of the commands that run server processes (``lbd serve``, ``lbd worker``,
``lbd admin``): settings from the environment plus the options given, or a refusal naming each bad
``LBD_*`` variable (exit status 2) before anything starts; values lowered to the server caps are
said once, on stderr. ``lbd serve`` and ``lbd worker`` log in one format. Each runs off the
cores reserved for timed ROBO episodes where the host has others (:mod:`sandbox.cores`)."""

from __future__ import annotations

import logging
import sys
from typing import Any

import click

from sandbox.cores import leave_reserved
from server.settings import Settings, SettingsError, load_settings


def configure_logging(level: str) -> None:
    """Root logging at ``level`` (``--log-level``), one format for every server process's lines."""
    logging.basicConfig(
        level=level.upper(), format="%(asctime)s %(levelname)s %(name)s %(message)s"
    )


def settings_or_refuse(command: str, **options: Any) -> Settings:
    """``options`` left ``None`` (not given on the command line) leave the environment's value."""
    try:
        settings = load_settings(**options)
    except SettingsError as exc:
        click.echo(f"lbd {command}: refusing to start:\n{exc}", err=True)
        sys.exit(2)
    for warning in settings.robo_limit_warnings():
        click.echo(f"WARNING: {warning}", err=True)
    leave_reserved(settings.core_plan())  # timed ROBO episodes take those, one per core
    return settings
