"""Accounts: a participant reads its profile; organizers manage teams, users and tokens."""

from __future__ import annotations

from fastapi import APIRouter, status
from sqlalchemy import select
from sqlalchemy.orm import selectinload

from server.api.deps import Ctx, CurrentUser, Organizer
from server.api.params import DbId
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
def me(ctx: Ctx, principal: CurrentUser) -> Profile:
    """The caller's own profile and tokens (never the tokens themselves)."""
    with ctx.db.read() as session:
        user = session.get(User, principal.user_id)
        if user is None:
            raise ApiProblemError(401, "invalid_token", "the token's user is gone")
        tokens = session.scalars(
            select(ApiToken).where(ApiToken.user_id == user.id).order_by(ApiToken.id)
        ).all()
        return Profile(user=user_out(user), tokens=[token_out(t) for t in tokens])


@router.get("/teams", response_model=list[TeamOut])
def list_teams(ctx: Ctx, _: Organizer) -> list[TeamOut]:
    with ctx.db.read() as session:
        return [TeamOut.model_validate(t) for t in session.scalars(select(Team).order_by(Team.id))]


@router.post(
    "/teams",
    response_model=TeamOut,
    status_code=status.HTTP_201_CREATED,
    responses=responses(409, 422),
)
def create_team(body: TeamIn, ctx: Ctx, organizer: Organizer) -> TeamOut:
    with ctx.db.write() as session:
        return TeamOut.model_validate(accounts.create_team(session, body.name, organizer.actor))


@router.get("/users", response_model=list[UserOut])
def list_users(ctx: Ctx, _: Organizer) -> list[UserOut]:
    with ctx.db.read() as session:
        users = session.scalars(select(User).options(selectinload(User.team)).order_by(User.id))
        return [user_out(u) for u in users]


@router.post(
    "/users",
    response_model=NewUser,
    status_code=status.HTTP_201_CREATED,
    responses=responses(409, 422),
)
def create_user(body: UserIn, ctx: Ctx, organizer: Organizer) -> NewUser:
    """Create a user (and its team if new); the response carries its first token, once."""
    with ctx.db.write() as session:
        user, token = accounts.create_user(
            session, body.name, body.role, body.team, organizer.actor
        )
        return NewUser(user=user_out(user), token=token)


@router.get("/users/{user_id}/tokens", response_model=list[TokenOut], responses=responses(404))
def list_tokens(user_id: DbId, ctx: Ctx, _: Organizer) -> list[TokenOut]:
    with ctx.db.read() as session:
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
    responses=responses(404, 409, 422),
)
def issue_token(user_id: DbId, body: TokenIn, ctx: Ctx, organizer: Organizer) -> NewToken:
    with ctx.db.write() as session:
        user = session.get(User, user_id)
        if user is None:
            raise ApiProblemError(404, "user_not_found", f"no user {user_id}")
        row, token = accounts.issue_token(session, user, body.label, organizer.actor)
        return NewToken(token=token, info=token_out(row))


@router.post("/tokens/{token_id}/revoke", response_model=TokenOut, responses=responses(404))
def revoke_token(token_id: DbId, ctx: Ctx, organizer: Organizer) -> TokenOut:
    """Revoke the token; the browser sessions signed in with it end too."""
    with ctx.db.write() as session:
        return token_out(accounts.revoke_token(session, token_id, organizer.actor))


@router.post("/users/{user_id}/deactivate", response_model=UserOut, responses=responses(404, 409))
def deactivate_user(user_id: DbId, ctx: Ctx, organizer: Organizer) -> UserOut:
    """Deactivate a user: every token is revoked and every browser session ends at once; no
    token can be issued to them until they are activated again. Their submissions stay."""
    with ctx.db.write() as session:
        user = accounts.deactivate_user(session, user_id, organizer.actor)
        session.flush()
        return user_out(user)


@router.post("/users/{user_id}/activate", response_model=UserOut, responses=responses(404))
def activate_user(user_id: DbId, ctx: Ctx, organizer: Organizer) -> UserOut:
    """Let a deactivated user in again. Their old tokens stay revoked: issue a new one."""
    with ctx.db.write() as session:
        user = accounts.activate_user(session, user_id, organizer.actor)
        session.flush()
        return user_out(user)
