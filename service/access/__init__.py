"""Who may call the service: tokens, the principal of a request, roles, rate limits.

One module per job:

* ``roles`` -- :class:`~.roles.Principal`, the roles and what each implies;
* ``tokens`` -- the tokens file (hashes only), new tokens and their secrets;
* ``store`` -- where tokens are kept (:class:`~.store.TokenStore`: a file, or the shared
  store of replicas in ``service/replicas/token_store.py``);
* ``registry`` -- the tokens in force, re-read when the file changes;
* ``rate`` -- a token bucket per token.

Domain code: no web framework here (``service/http/auth.py`` applies it to requests).
"""

from slipkb.service.access.rate import RateLimiter
from slipkb.service.access.registry import TokenRegistry
from slipkb.service.access.roles import LOCAL, ROLES, Principal, anonymous, granted
from slipkb.service.access.store import TokenNotFound, TokensFile, TokenStore
from slipkb.service.access.tokens import (
    TokenInputError,
    TokenRecord,
    TokensFileError,
    new_token,
    read_tokens,
    update_tokens,
    write_tokens,
)

__all__ = [
    "LOCAL",
    "ROLES",
    "Principal",
    "RateLimiter",
    "TokenInputError",
    "TokenNotFound",
    "TokenRecord",
    "TokenRegistry",
    "TokenStore",
    "TokensFile",
    "TokensFileError",
    "anonymous",
    "granted",
    "new_token",
    "read_tokens",
    "update_tokens",
    "write_tokens",
]
