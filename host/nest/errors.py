"""A refusal with an HTTP status, raised by the store and turned into a JSON reply by the app."""

from __future__ import annotations


class NestError(Exception):
    def __init__(self, status: int, detail: str, **extra):
        super().__init__(detail)
        self.status = status
        self.detail = detail
        self.extra = extra  # more fields of the JSON reply (e.g. a refused claim's winner)

    def body(self) -> dict:
        return {"detail": self.detail, **self.extra}


def unavailable(exc: Exception) -> NestError:
    """A database failure (disk full, I/O error, locked too long) as a 503: nothing of the request
    was committed, so the robot should send it again later."""
    return NestError(503, f"the nest's database is unavailable ({exc}): nothing was stored, retry later")
