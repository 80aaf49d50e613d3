"""API keys: ``Authorization: Bearer <key>``. Write routes always need a key with write
rights; read routes need a key (read or write) only when ``read_requires_key`` is set.
Keys are compared in constant time, against every configured key (no early exit)."""

from __future__ import annotations

import hmac
from typing import Annotated, Literal

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from services.gateway.errors import ApiError

Role = Literal["read", "write"]
CHALLENGE = {"WWW-Authenticate": "Bearer"}


class ApiKeys:
    """The configured keys and the checks of each kind of route."""

    def __init__(
        self, read_keys: tuple[str, ...], write_keys: tuple[str, ...], read_requires_key: bool
    ) -> None:
        self._keys = [(k.encode(), "write") for k in write_keys]
        self._keys += [(k.encode(), "read") for k in read_keys]
        self.read_requires_key = read_requires_key

    def role_of(self, key: str) -> Role | None:
        """The role of a presented key, ``None`` when it matches no configured key."""
        presented = key.encode()
        found: Role | None = None
        for known, role in self._keys:
            if hmac.compare_digest(known, presented) and found != "write":
                found = role  # type: ignore[assignment]
        return found

    def check(self, credentials: HTTPAuthorizationCredentials | None, need: Role) -> None:
        """Raise the right ``ApiError`` unless ``credentials`` grant ``need``.

        Raises:
            ApiError: 401 without a key or with an unknown one, 403 for a read-only key on a
                write route.
        """
        if need == "read" and not self.read_requires_key:
            return
        if credentials is None or credentials.scheme.lower() != "bearer":
            raise ApiError(401, "missing_api_key", "this route needs an API key "
                           "(Authorization: Bearer <key>)", CHALLENGE)  # fmt: skip
        role = self.role_of(credentials.credentials)
        if role is None:
            raise ApiError(401, "invalid_api_key", "the API key is not valid", CHALLENGE)
        if need == "write" and role != "write":
            raise ApiError(403, "forbidden", "this API key has no write rights")


BEARER = HTTPBearer(auto_error=False, description="an API key: Authorization: Bearer <key>")
Credentials = Annotated[HTTPAuthorizationCredentials | None, Depends(BEARER)]


def require_read(request: Request, credentials: Credentials) -> None:
    """Dependency of the read routes (the app's ``ApiKeys`` are in ``app.state.api_keys``)."""
    request.app.state.api_keys.check(credentials, "read")


def require_write(request: Request, credentials: Credentials) -> None:
    """Dependency of the write routes."""
    request.app.state.api_keys.check(credentials, "write")


READ = [Depends(require_read)]
WRITE = [Depends(require_write)]
