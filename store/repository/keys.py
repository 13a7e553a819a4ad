"""API keys: creating, authenticating, listing and revoking them (tokens are stored only hashed)."""

from __future__ import annotations

import hashlib
import secrets
import uuid

from sqlalchemy import select
from sqlalchemy.orm import Session

from store.models import ApiKey, utcnow
from store.repository._common import as_uuid

TOKEN_PREFIX = "s2m_"


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def create_api_key(session: Session, *, name: str = "") -> tuple[ApiKey, str]:
    """A new key; returns the row and the token, which is shown once and stored only hashed."""
    token = TOKEN_PREFIX + secrets.token_urlsafe(32)
    key = ApiKey(name=name[:200], key_hash=hash_token(token), prefix=token[:12])
    session.add(key)
    session.flush()
    return key, token


def authenticate_api_key(session: Session, *, token: str, touch: bool = False) -> ApiKey | None:
    """The active (not revoked) key whose token this is, else None."""
    if not token:
        return None
    key = get_active_key(session, key_hash=hash_token(token))
    if key is None:
        return None
    if touch:
        key.last_used_at = utcnow()
        session.flush()
    return key


def get_active_key(session: Session, *, key_hash: str) -> ApiKey | None:
    """The active key whose token hashes to ``key_hash``, else None."""
    return session.scalar(select(ApiKey).where(ApiKey.key_hash == key_hash,
                                               ApiKey.revoked_at.is_(None)))


def get_api_key(session: Session, *, key_id: uuid.UUID | str) -> ApiKey | None:
    return session.get(ApiKey, as_uuid(key_id))


def list_api_keys(session: Session, *, include_revoked: bool = True) -> list[ApiKey]:
    query = select(ApiKey).order_by(ApiKey.created_at, ApiKey.id)
    if not include_revoked:
        query = query.where(ApiKey.revoked_at.is_(None))
    return list(session.scalars(query))


def revoke_api_key(session: Session, *, key: str) -> ApiKey | None:
    """Revoke by id or by the displayed prefix (must be unambiguous); None when nothing matched."""
    try:
        by_id = session.get(ApiKey, uuid.UUID(key))
        found = [] if by_id is None else [by_id]
    except ValueError:
        found = list(session.scalars(select(ApiKey).where(ApiKey.prefix == key)))
    if len(found) != 1:
        return None
    if found[0].revoked_at is None:
        found[0].revoked_at = utcnow()
        session.flush()
    return found[0]
