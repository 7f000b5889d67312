"""Entry point of the ``lbd`` console script.

Subcommands are imported only when invoked, so ``lbd score chem`` does not pay for importing the
web and database stacks. Each subcommand lives in the module named in :data:`COMMANDS`.
"""

from __future__ import annotations

import importlib

import click

# First: importing simulators pins the BLAS kernel before anything (matplotlib, say) loads numpy.
import simulators  # noqa: F401

#: command name -> "module:attribute" of a click command or group
COMMANDS: dict[str, str] = {
    "score": "server.cli.score:score",
    "bundle": "server.cli.bundle:bundle",
    "serve": "server.cli.serve:serve",
    "admin": "server.cli.admin:admin",
    "worker": "server.cli.worker:worker",
    "submit": "server.cli.submissions:submit",
    "status": "server.cli.submissions:status",
    "leaderboard": "server.cli.leaderboard:leaderboard",
    "rerun": "server.cli.results:rerun",
    "promote": "server.cli.results:promote",
    "publish": "server.cli.results:publish",
    "images": "server.cli.images:images",
    "runner": "server.cli.runner:runner",
    "competition": "server.cli.competition:competition",
}


class LazyGroup(click.Group):
    """A click group whose subcommands are imported on first use."""

    def __init__(self, *args: object, lazy: dict[str, str], **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.lazy = lazy

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted({*super().list_commands(ctx), *self.lazy})

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in self.lazy:
            module_name, attr = self.lazy[cmd_name].split(":")
            command = getattr(importlib.import_module(module_name), attr)
            if not isinstance(command, click.Command):
                raise TypeError(f"{self.lazy[cmd_name]} is not a click command")
            return command
        return super().get_command(ctx, cmd_name)


@click.group(cls=LazyGroup, lazy=COMMANDS, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="lbd-eval", prog_name="lbd")
def cli() -> None:
    """lbd-eval: score, serve and run Learning-by-Doing style control competitions."""


def main() -> None:
    cli()


if __name__ == "__main__":
    main()
