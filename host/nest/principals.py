"""Who may talk to the nest: robots, operators and viewers, each with its own bearer token.

A token is 32 random bytes (URL-safe text) shown once; only its SHA-256 is stored. A plain,
unsalted hash is enough here because the token is random and long, not a password a person
chose: nothing can be guessed from the hash, and it lets a request be looked up by an index.
"""

from __future__ import annotations

import hashlib
import re
import secrets
import sqlite3
import time
from dataclasses import dataclass

from harvester_common.errors import UserError

ROLES = ("robot", "operator", "viewer")
NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"
_NAME = re.compile(NAME_PATTERN)


@dataclass(frozen=True)
class Principal:
    name: str
    role: str


def token_hash(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def check_name(name: str, what: str = "name") -> str:
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise UserError(f"{what} {name!r} is not valid: use 1-64 letters, digits, '_', '.' or '-', "
                        f"starting with a letter or digit")
    return name


def add(conn: sqlite3.Connection, name: str, role: str) -> str:
    """Creates a principal and returns its token (the only time it is known)."""
    check_name(name)
    if role not in ROLES:
        raise UserError(f"role {role!r} is not one of {', '.join(ROLES)}")
    token = secrets.token_urlsafe(32)
    try:
        conn.execute("INSERT INTO principals (name, role, token_hash, created_at) VALUES (?, ?, ?, ?)",
                     (name, role, token_hash(token), time.time()))
    except sqlite3.IntegrityError:
        raise UserError(f"a principal named {name!r} already exists") from None
    return token


def revoke(conn: sqlite3.Connection, name: str) -> None:
    cur = conn.execute("UPDATE principals SET revoked_at = ? WHERE name = ? AND revoked_at IS NULL",
                       (time.time(), name))
    if cur.rowcount == 0:
        raise UserError(f"no active principal named {name!r}")


def lookup(conn: sqlite3.Connection, token: str) -> Principal | None:
    row = conn.execute("SELECT name, role FROM principals WHERE token_hash = ? AND revoked_at IS NULL",
                       (token_hash(token),)).fetchone()
    return Principal(row[0], row[1]) if row else None


def revocation_mark(conn: sqlite3.Connection) -> tuple:
    """Changes whenever a token is revoked (the server's token cache watches it)."""
    return tuple(conn.execute("SELECT COUNT(revoked_at), MAX(revoked_at) FROM principals").fetchone())


def listing(conn: sqlite3.Connection, role: str | None = None) -> list[dict]:
    sql = "SELECT name, role, created_at, revoked_at FROM principals"
    args: tuple = ()
    if role:
        sql += " WHERE role = ?"
        args = (role,)
    return [{"name": r[0], "role": r[1], "created_at": iso(r[2]), "revoked_at": iso(r[3])}
            for r in conn.execute(sql + " ORDER BY name", args)]


def iso(unix: float | None) -> str | None:
    if unix is None:
        return None
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(unix)) + f".{int(unix % 1 * 1000):03d}Z"
