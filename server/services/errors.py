"""Errors the service layer raises; the API turns each into a problem+json response.

``code`` is stable (clients and tests match on it); ``status`` is the HTTP status it maps to.
"""

from __future__ import annotations

from typing import Any


class ServiceError(Exception):
    status = 400
    code = "bad_request"

    def __init__(self, detail: str, *, code: str | None = None, **extra: Any) -> None:
        super().__init__(detail)
        self.detail = detail
        if code is not None:
            self.code = code
        self.extra = extra


class NotFoundError(ServiceError):
    status = 404
    code = "not_found"


class ForbiddenError(ServiceError):
    status = 403
    code = "forbidden"


class ConflictError(ServiceError):
    status = 409
    code = "conflict"


class QuotaExceededError(ServiceError):
    status = 429
    code = "quota_exceeded"


class PayloadTooLargeError(ServiceError):
    status = 413
    code = "upload_too_large"


class InvalidUploadError(ServiceError):
    """A SubmissionError from a validator: ``code`` is its rule, ``extra`` has the location."""

    status = 422
    code = "invalid_submission"


class InvalidBundleError(ServiceError):
    """A competition bundle that fails verification; ``extra["problems"]`` lists each one."""

    status = 422
    code = "bundle_invalid"
