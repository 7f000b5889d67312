"""The evaluation service: FastAPI app, settings, database, queue and workers, and the CLI."""
