"""Accounts: a participant reads its profile; organizers manage teams, users and tokens."""

from __future__ import annotations

from fastapi import APIRouter, status
from sqlalchemy import select
from sqlalchemy.orm import selectinload

from server.api.deps import CurrentUser, Organizer, ReadSession, WriteSession
from server.api.problems import ApiProblemError, responses
from server.api.schemas.accounts import (
    NewToken,
    NewUser,
    Profile,
    TeamIn,
    TeamOut,
    TokenIn,
    TokenOut,
    UserIn,
    UserOut,
)
from server.api.serializers import token_out, user_out
from server.db.models import ApiToken, Team, User
from server.services import accounts

router = APIRouter(prefix="/api/v1", tags=["accounts"], responses=responses(401, 403))


@router.get("/me", response_model=Profile)
def me(session: ReadSession, principal: CurrentUser) -> Profile:
    """The caller's own profile and tokens (never the tokens themselves)."""
    user = session.get(User, principal.user_id)
    assert user is not None
    tokens = session.scalars(
        select(ApiToken).where(ApiToken.user_id == user.id).order_by(ApiToken.id)
    ).all()
    return Profile(user=user_out(user), tokens=[token_out(t) for t in tokens])


@router.get("/teams", response_model=list[TeamOut])
def list_teams(session: ReadSession, _: Organizer) -> list[TeamOut]:
    return [TeamOut.model_validate(t) for t in session.scalars(select(Team).order_by(Team.id))]


@router.post(
    "/teams",
    response_model=TeamOut,
    status_code=status.HTTP_201_CREATED,
    responses=responses(409, 422),
)
def create_team(body: TeamIn, session: WriteSession, organizer: Organizer) -> TeamOut:
    return TeamOut.model_validate(accounts.create_team(session, body.name, organizer.actor))


@router.get("/users", response_model=list[UserOut])
def list_users(session: ReadSession, _: Organizer) -> list[UserOut]:
    users = session.scalars(select(User).options(selectinload(User.team)).order_by(User.id))
    return [user_out(u) for u in users]


@router.post(
    "/users",
    response_model=NewUser,
    status_code=status.HTTP_201_CREATED,
    responses=responses(409, 422),
)
def create_user(body: UserIn, session: WriteSession, organizer: Organizer) -> NewUser:
    """Create a user (and its team if new); the response carries its first token, once."""
    user, token = accounts.create_user(session, body.name, body.role, body.team, organizer.actor)
    return NewUser(user=user_out(user), token=token)


@router.get("/users/{user_id}/tokens", response_model=list[TokenOut], responses=responses(404))
def list_tokens(user_id: int, session: ReadSession, _: Organizer) -> list[TokenOut]:
    if session.get(User, user_id) is None:
        raise ApiProblemError(404, "user_not_found", f"no user {user_id}")
    tokens = session.scalars(
        select(ApiToken).where(ApiToken.user_id == user_id).order_by(ApiToken.id)
    ).all()
    return [token_out(t) for t in tokens]


@router.post(
    "/users/{user_id}/tokens",
    response_model=NewToken,
    status_code=status.HTTP_201_CREATED,
    responses=responses(404, 422),
)
def issue_token(
    user_id: int, body: TokenIn, session: WriteSession, organizer: Organizer
) -> NewToken:
    user = session.get(User, user_id)
    if user is None:
        raise ApiProblemError(404, "user_not_found", f"no user {user_id}")
    row, token = accounts.issue_token(session, user, body.label, organizer.actor)
    return NewToken(token=token, info=token_out(row))


@router.post("/tokens/{token_id}/revoke", response_model=TokenOut, responses=responses(404))
def revoke_token(token_id: int, session: WriteSession, organizer: Organizer) -> TokenOut:
    return token_out(accounts.revoke_token(session, token_id, organizer.actor))
