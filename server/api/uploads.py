"""Reading an upload's multipart body: only after the uploader is known, once per user at a time,
in memory.

FastAPI reads (and Starlette spools to disk) a declared ``File()`` body before any dependency
runs, so an anonymous client could make the server store 64 MiB per connection before its token
was checked. The upload routes instead declare no body parameter: their dependencies
authenticate first, then :func:`read_upload` parses the body itself, keeping the file in memory
(the cap is enforced while reading, by :mod:`server.api.body_limit`), and :func:`upload_slot`
refuses a user's upload beyond ``max_concurrent_uploads`` before a byte of its body is read.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass, field
from typing import Any, Final

from fastapi import Request
from starlette.datastructures import UploadFile
from starlette.formparsers import MultiPartException, MultiPartParser
from starlette.requests import ClientDisconnect

from server.api.body_limit import OVERHEAD
from server.api.problems import ApiProblemError

#: the OpenAPI ``requestBody`` of an upload route (the body is not a FastAPI parameter)
UPLOAD_BODY: Final[dict[str, Any]] = {
    "requestBody": {
        "required": True,
        "content": {
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "required": ["file"],
                    "properties": {
                        "file": {
                            "type": "string",
                            "format": "binary",
                            "description": "a CHEM CSV or a ROBO zip / controller.py",
                        }
                    },
                }
            }
        },
    }
}


@dataclass(frozen=True)
class UploadForm:
    """The uploaded file and the form's other (text) fields."""

    filename: str | None
    data: bytes
    fields: dict[str, str] = field(default_factory=dict)


class _InMemoryParser(MultiPartParser):
    """Starlette's multipart parser with files kept in memory up to the body cap (never a temp
    file: the body limit has already bounded what can arrive)."""

    def __init__(self, request: Request, max_bytes: int) -> None:
        super().__init__(request.headers, request.stream(), max_files=1, max_fields=8)
        self.spool_max_size = max_bytes + 2 * OVERHEAD


def _invalid(detail: str, loc: list[str]) -> ApiProblemError:
    return ApiProblemError(
        422,
        "request_invalid",
        f"the request does not match the API: {detail}",
        errors=[{"loc": loc, "msg": detail, "type": "multipart"}],
    )


async def read_upload(request: Request, *, max_bytes: int, file_field: str = "file") -> UploadForm:
    """The multipart body's ``file_field`` file and text fields; a 422 problem when the body is
    not multipart, malformed, or has no such file."""
    content_type = request.headers.get("content-type", "")
    if not content_type.lower().startswith("multipart/form-data"):
        raise _invalid("the body must be multipart/form-data with a file", ["body", file_field])
    try:
        form = await _InMemoryParser(request, max_bytes).parse()
    except MultiPartException as exc:
        raise _invalid(exc.message, ["body"]) from None
    except ClientDisconnect:
        raise ApiProblemError(400, "client_disconnected", "the body ended early") from None
    try:
        upload: UploadFile | None = None
        fields: dict[str, str] = {}
        for name, value in form.multi_items():
            if isinstance(value, str):
                fields[name] = value
            elif name == file_field and upload is None:
                upload = value
        if upload is None:
            raise _invalid(f"body.{file_field}: Field required", ["body", file_field])
        upload.file.seek(0)
        data = upload.file.read()
        return UploadForm(filename=upload.filename, data=data, fields=fields)
    finally:
        await form.close()


#: uploads in progress per user in this process (the event loop's own; no lock needed)
_in_progress: Counter[int] = Counter()


@asynccontextmanager
async def upload_slot(user_id: int, limit: int) -> AsyncIterator[None]:
    """One of the user's ``limit`` concurrent upload slots, or a 429 problem."""
    if _in_progress[user_id] >= limit:
        raise ApiProblemError(
            429,
            "too_many_concurrent_uploads",
            f"you already have {limit} upload(s) in progress; wait for one to finish",
            limit=limit,
        )
    _in_progress[user_id] += 1
    try:
        yield
    finally:
        _in_progress[user_id] -= 1
        if _in_progress[user_id] <= 0:
            del _in_progress[user_id]
