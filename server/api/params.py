"""Types of request parameters that name database rows.

An id is a positive 64-bit integer (PostgreSQL ``bigint``/``integer`` columns, SQLite's INTEGER).
A larger number can name no row; passed on, it made the database driver fail (a 500). Declared
with these types, such a value is a 422 problem naming the parameter, documented in the OpenAPI
schema as ``minimum``/``maximum``.
"""

from __future__ import annotations

from typing import Annotated, Final

from annotated_types import Ge, Le

INT64_MAX: Final = 2**63 - 1

#: the id of a row (a phase, submission, result set, user, token ...)
DbId = Annotated[int, Ge(1), Le(INT64_MAX)]
#: a count or position that goes into SQL (OFFSET, a quota): 0 .. 2^63 - 1
DbCount = Annotated[int, Ge(0), Le(INT64_MAX)]
#: the largest quota: uploads per team and phase (a 32-bit column, summed with grants in SQL)
QUOTA_MAX: Final = 10**9
#: the JSON-schema pattern of text stored in the database: no NUL (PostgreSQL refuses it)
NO_NUL: Final = r"^[^\x00]*$"
