"""The OpenAPI document as the API actually answers.

FastAPI's generated document says less than the app does, and schemathesis holds the app to the
document: every response status and media type an operation can give must be listed. What this
module adds to every operation, where it applies:

* 422 as ``application/problem+json`` (a :class:`server.api.problems.Problem`), not FastAPI's
  ``HTTPValidationError`` as ``application/json``: every error here is problem+json;
* 400 (a body that cannot be decoded) and 413 (over the upload cap, :mod:`server.api.body_limit`)
  for operations with a request body;
* 401 for operations that read a token, and 404 for operations with path parameters;
* optional authentication as optional: public operations that show organizers more declare
  ``HTTPBearer`` *or nothing* (``[{"HTTPBearer": []}, {}]``).
"""

from __future__ import annotations

from http import HTTPStatus
from typing import Any, Final

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from server.api.problems import Problem

#: the scheme name of ``server.api.deps.optional_bearer``
OPTIONAL_SCHEME: Final = "OptionalBearer"
REQUIRED_SCHEME: Final = "HTTPBearer"
_PROBLEM_MEDIA_TYPE: Final = "application/problem+json"
_PROBLEM_REF: Final = {"$ref": "#/components/schemas/Problem"}
_METHODS: Final = frozenset({"get", "put", "post", "delete", "patch", "head", "options", "trace"})


def _problem(status: int, description: str | None = None) -> dict[str, Any]:
    return {
        "description": description or HTTPStatus(status).phrase,
        "content": {_PROBLEM_MEDIA_TYPE: {"schema": _PROBLEM_REF}},
    }


def complete(spec: dict[str, Any]) -> dict[str, Any]:
    """``spec`` (FastAPI's document) with the responses and security the app really has."""
    for item in spec.get("paths", {}).values():
        for method, op in item.items():
            if method not in _METHODS:
                continue
            responses: dict[str, Any] = op.setdefault("responses", {})
            if "422" in responses or op.get("parameters") or "requestBody" in op:
                responses["422"] = _problem(422, "the request does not match the API")
            if "requestBody" in op:
                responses.setdefault("400", _problem(400, "the body cannot be decoded"))
                responses.setdefault("413", _problem(413, "the body is over the upload cap"))
            if any(p.get("in") == "path" for p in op.get("parameters", [])):
                responses.setdefault("404", _problem(404))
            security = op.get("security")
            if security:
                responses.setdefault("401", _problem(401, "the token is missing or unknown"))
                if all(set(s) == {OPTIONAL_SCHEME} for s in security):
                    op["security"] = [{REQUIRED_SCHEME: []}, {}]
    schemas = spec.setdefault("components", {}).setdefault("schemas", {})
    schemas["Problem"] = Problem.model_json_schema(ref_template="#/components/schemas/{model}")
    for unused in ("HTTPValidationError", "ValidationError"):
        schemas.pop(unused, None)
    schemes = spec.get("components", {}).get("securitySchemes", {})
    optional = schemes.pop(OPTIONAL_SCHEME, None)
    if optional is not None:
        schemes.setdefault(REQUIRED_SCHEME, {**optional, "description": optional["description"]})
    return spec


def install(app: FastAPI) -> None:
    """Serve :func:`complete`'s document at ``app.openapi_url`` (built once, on first use)."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = complete(
                get_openapi(
                    title=app.title,
                    version=app.version,
                    description=app.description,
                    routes=app.routes,
                )
            )
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
