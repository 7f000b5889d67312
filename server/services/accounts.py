"""Teams, users and tokens: creation by organizers (or ``lbd admin``), authentication by token,
revocation and deactivation (which end the browser sessions of :mod:`server.services.sessions`)."""

from __future__ import annotations

from sqlalchemy import bindparam, select, update
from sqlalchemy.orm import Session

from server.db.base import utcnow
from server.db.models import ApiToken, Role, Team, User
from server.services import audit, sessions
from server.services.audit import Actor
from server.services.errors import ConflictError, NotFoundError
from server.services.principal import Principal
from server.services.tokens import display_prefix, hash_token, new_token


def get_or_create_team(session: Session, name: str, actor: Actor) -> Team:
    team = session.scalar(select(Team).where(Team.name == name))
    if team is None:
        team = Team(name=name)
        session.add(team)
        session.flush()
        audit.record(session, actor, "team.created", f"team:{team.id}", name=name)
    return team


def create_team(session: Session, name: str, actor: Actor) -> Team:
    if session.scalar(select(Team.id).where(Team.name == name)) is not None:
        raise ConflictError(f"team {name!r} exists", code="team_exists")
    return get_or_create_team(session, name, actor)


def create_user(
    session: Session, name: str, role: Role, team_name: str | None, actor: Actor
) -> tuple[User, str]:
    """A new user (and its team if new) with a first token; returns the token in clear, once."""
    if session.scalar(select(User.id).where(User.name == name)) is not None:
        raise ConflictError(f"user {name!r} exists", code="user_exists")
    if role is Role.PARTICIPANT and not team_name:
        raise ConflictError("a participant needs a team", code="team_required")
    team = get_or_create_team(session, team_name, actor) if team_name else None
    user = User(name=name, role=role, team=team)
    session.add(user)
    session.flush()
    audit.record(
        session,
        actor,
        "user.created",
        f"user:{user.id}",
        name=name,
        role=role.value,
        team=team_name,
    )
    _, token = issue_token(session, user, "initial", actor)
    return user, token


def issue_token(session: Session, user: User, label: str, actor: Actor) -> tuple[ApiToken, str]:
    if not user.active:
        raise ConflictError(
            f"user {user.name!r} is deactivated; activate it first", code="user_inactive"
        )
    token = new_token()
    row = ApiToken(
        user=user, token_hash=hash_token(token), prefix=display_prefix(token), label=label
    )
    session.add(row)
    session.flush()
    audit.record(session, actor, "token.issued", f"user:{user.id}", token_id=row.id, label=label)
    return row, token


def revoke_token(session: Session, token_id: int, actor: Actor) -> ApiToken:
    """Revoke the token and end every browser session opened with it."""
    row = session.get(ApiToken, token_id)
    if row is None:
        raise NotFoundError(f"no token {token_id}")
    if row.revoked_at is None:
        now = utcnow()
        row.revoked_at = now
        ended = sessions.end_for_token(session, row.id, now)
        audit.record(
            session,
            actor,
            "token.revoked",
            f"user:{row.user_id}",
            token_id=row.id,
            sessions_ended=ended,
        )
    return row


def get_user(session: Session, user_id: int) -> User:
    user = session.get(User, user_id)
    if user is None:
        raise NotFoundError(f"no user {user_id}", code="user_not_found")
    return user


def find_user(session: Session, name: str) -> User:
    """The user called ``name`` (how ``lbd admin`` names users)."""
    user = session.scalar(select(User).where(User.name == name))
    if user is None:
        raise NotFoundError(f"no user {name!r}", code="user_not_found")
    return user


def deactivate_user(session: Session, user_id: int, actor: Actor) -> User:
    """Deactivate the user: every token revoked, every browser session ended, no new token.

    The user's submissions and results stay as they are (deactivation is about access, not
    about the competition). Organizers cannot deactivate themselves (no lock-out by mistake).
    """
    user = get_user(session, user_id)
    if actor.user_id == user.id:
        raise ConflictError(
            "you cannot deactivate yourself; ask another organizer", code="cannot_deactivate_self"
        )
    if not user.active:
        return user
    now = utcnow()
    user.active = False
    revoked = (
        session.execute(
            update(ApiToken)
            .where(ApiToken.user_id == user.id, ApiToken.revoked_at.is_(None))
            .values(revoked_at=now)
            .returning(ApiToken.id)
        )
        .scalars()
        .all()
    )
    ended = sessions.end_for_user(session, user.id, now)
    audit.record(
        session,
        actor,
        "user.deactivated",
        f"user:{user.id}",
        tokens_revoked=len(revoked),
        token_ids=sorted(revoked),
        sessions_ended=ended,
    )
    return user


def activate_user(session: Session, user_id: int, actor: Actor) -> User:
    """Let a deactivated user in again; their old tokens stay revoked (issue a new one)."""
    user = get_user(session, user_id)
    if not user.active:
        user.active = True
        audit.record(session, actor, "user.activated", f"user:{user.id}")
    return user


def authenticate(session: Session, token: str) -> User | None:
    """The active user owning an unrevoked ``token``, else None."""
    row = session.execute(
        select(ApiToken, User)
        .join(User, ApiToken.user_id == User.id)
        .where(ApiToken.token_hash == hash_token(token))
    ).first()
    if row is None:
        return None
    api_token, user = row
    if api_token.revoked_at is not None or not user.active:
        return None
    return user


#: the identity behind a token hash, built once (the statement every authenticated request runs)
_IDENTIFY = (
    select(User.id, User.name, User.role, User.team_id, Team.name)
    .select_from(ApiToken)
    .join(User, ApiToken.user_id == User.id)
    .outerjoin(Team, User.team_id == Team.id)
    .where(
        ApiToken.token_hash == bindparam("token_hash"),
        ApiToken.revoked_at.is_(None),
        User.active.is_(True),
    )
)


def identify(session: Session, token: str) -> Principal | None:
    """The active user owning an unrevoked ``token`` (with its team's name), else None.

    One prepared Core statement on the session's connection: no ORM work per request."""
    row = session.connection().execute(_IDENTIFY, {"token_hash": hash_token(token)}).first()
    if row is None:
        return None
    return Principal(user_id=row[0], name=row[1], role=row[2], team_id=row[3], team=row[4])


def has_organizer(session: Session) -> bool:
    return session.scalar(select(User.id).where(User.role == Role.ORGANIZER).limit(1)) is not None
