"""Types of request parameters that name database rows.

An id is a positive integer of at most 2^31 - 1, the range of the id columns (PostgreSQL
``integer``; SQLAlchemy casts the bound value to it, so a larger one fails there, and one above
int64 fails on SQLite too: 500s). Declared with these types, a number over the bound is a 422
problem naming the parameter, documented as ``minimum``/``maximum`` (exactly representable as a
JSON number, so every client and schema validator reads the bound as we do).
"""

from __future__ import annotations

from typing import Annotated, Final

from annotated_types import Ge, Le

ID_MAX: Final = 2**31 - 1

#: the id of a row (a phase, submission, result set, user, token ...)
DbId = Annotated[int, Ge(1), Le(ID_MAX)]
#: a count or position that goes into SQL (OFFSET): 0 .. 2^31 - 1
DbCount = Annotated[int, Ge(0), Le(ID_MAX)]
#: the largest quota: uploads per team and phase (a 32-bit column, summed with grants in SQL)
QUOTA_MAX: Final = 10**9
#: the JSON-schema pattern of text stored in the database: no NUL (PostgreSQL refuses it)
NO_NUL: Final = r"^[^\x00]*$"
