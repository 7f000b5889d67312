"""The HTTP API under ``/api/v1``: routers, schemas, auth dependencies, problem+json errors."""
