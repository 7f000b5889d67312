"""Alembic migrations of the service database (script_location = migrations)."""
