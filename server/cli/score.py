"""``lbd score chem|robo``: score one submission locally, printing what the 2021 evaluator printed.

Exit codes (the contract other tools rely on): 0 scored, 2 invalid submission (reason on stderr),
1 internal failure.
"""

from __future__ import annotations

import click

from server.cli.main import LazyGroup

EXIT_SCORED = 0
EXIT_INTERNAL = 1
EXIT_INVALID = 2


@click.group(
    cls=LazyGroup,
    lazy={"chem": "server.cli.score_chem:chem", "robo": "server.cli.score_robo:robo"},
)
def score() -> None:
    """Score a CHEM CSV or a ROBO controller against the bundled competition."""
