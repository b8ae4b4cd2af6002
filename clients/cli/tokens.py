"""``slipkb token add|list|remove``: the tokens of ``slipkb serve --tokens FILE``, or of the
replicas' shared store (``--store URL``, served with ``--tokens-in-store``).

These change the file or the store directly (no service needed); a running service picks
the change up within a second (a file) or on the news of it (every replica of the store).
The secret of a new token is printed once, and only its hash is stored.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import TYPE_CHECKING

from slipkb.clients.cli.commands import add_command
from slipkb.clients.cli.options import shared_store_url

if TYPE_CHECKING:
    from slipkb.service.access import TokenStore


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    token = add_command(sub, "token")
    token_sub = token.add_subparsers(dest="token_command", metavar="ACTION", required=True)

    add = token_sub.add_parser("add", help="create a token; prints its secret once")
    _file_option(add)
    add.add_argument("--subject", required=True,
                     help="who it is for (the author of their knowledge-base revisions)")
    add.add_argument("--roles", required=True, metavar="ROLE[,ROLE...]",
                     help="read, plan, edit, worker, admin")
    add.add_argument("--robots", default=None, metavar="ID[,ID...]",
                     help="bind it to these robots (a worker token: the robots it may serve)")
    add.add_argument("--rate", type=float, default=None, metavar="N",
                     help="its own requests per second (default: the service's)")
    add.add_argument("--json", action="store_true", help="print the token and secret as JSON")
    add.set_defaults(func=_add)

    listing = token_sub.add_parser("list", help="the tokens: id, subject, roles, robots, created")
    _file_option(listing)
    listing.add_argument("--json", action="store_true", help="print JSON")
    listing.set_defaults(func=_list)

    remove = token_sub.add_parser("remove", help="remove a token (by id)")
    _file_option(remove)
    remove.add_argument("id", help="the token's id (slipkb token list)")
    remove.set_defaults(func=_remove)


def _file_option(parser: argparse.ArgumentParser) -> None:
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--tokens", type=Path, default=None, metavar="FILE",
                       help="the tokens file (default: $SLIPKB_TOKENS_FILE)")
    where.add_argument("--store", default=None, metavar="URL",
                       help="the shared store of replicas (postgresql://...) whose tokens "
                       "slipkb serve --store URL --tokens-in-store takes (default: "
                       "$SLIPKB_STORE where $SLIPKB_TOKENS_IN_STORE is true)")


def _store(args: argparse.Namespace) -> TokenStore:
    """The store ``--tokens FILE`` or ``--store URL`` names; without either, the one
    ``slipkb serve`` would take from the same environment: ``$SLIPKB_TOKENS_FILE``, or
    ``$SLIPKB_STORE`` where ``$SLIPKB_TOKENS_IN_STORE`` is true."""
    from slipkb.service.access import TokensFile

    url, said = args.store, "--store"
    if url is None and args.tokens is None and not os.environ.get("SLIPKB_TOKENS_FILE"):
        url, said = _store_of_the_environment(), "SLIPKB_STORE"
    if url is not None:
        from slipkb.service.replicas.token_store import PostgresTokenStore

        # The news of a change say who made it: this command, not a replica.
        return PostgresTokenStore(shared_store_url(url, said), "slipkb-token")
    if args.tokens is not None:
        return TokensFile(Path(args.tokens))
    return TokensFile(Path(os.environ["SLIPKB_TOKENS_FILE"]))


def _store_of_the_environment() -> str:
    """``$SLIPKB_STORE`` when ``$SLIPKB_TOKENS_IN_STORE`` says the tokens are there (as it
    says to ``slipkb serve``); a clear error otherwise."""
    from pydantic import TypeAdapter, ValidationError
    from slipkb.ontology.errors import SlipkbError

    url = os.environ.get("SLIPKB_STORE")
    flag = os.environ.get("SLIPKB_TOKENS_IN_STORE", "false")
    try:
        in_store = TypeAdapter(bool).validate_python(flag)
    except ValidationError:
        raise SlipkbError(f"SLIPKB_TOKENS_IN_STORE={flag!r}: expected true or false") from None
    if url and in_store:
        return url
    hint = (" (SLIPKB_STORE is set, but SLIPKB_TOKENS_IN_STORE is not true: slipkb serve "
            "does not take its tokens from there either)" if url else "")
    raise SlipkbError("which tokens? give --tokens FILE (or set SLIPKB_TOKENS_FILE), or "
                      "--store URL for the shared store of replicas (or set SLIPKB_STORE "
                      f"and SLIPKB_TOKENS_IN_STORE=true){hint}")


def _split(text: str) -> list[str]:
    return [part.strip() for part in text.split(",") if part.strip()]


def _add(args: argparse.Namespace) -> int:
    store = _store(args)
    robots = None if args.robots is None else _split(args.robots)
    record, secret = store.add(args.subject, _split(args.roles), robots, rate=args.rate)
    if args.json:
        print(json.dumps({**record.public(), "secret": secret}, indent=2))
        return 0
    bound = f", robots {', '.join(record.robots)}" if record.robots is not None else ""
    print(f"token {record.id} for {record.subject} (roles {', '.join(record.roles)}{bound}) "
          f"added to {store.where}")
    print(f"secret (shown once, only its hash is kept): {secret}")
    return 0


def _list(args: argparse.Namespace) -> int:
    records = _store(args).records()
    if args.json:
        print(json.dumps([r.public() for r in records], indent=2))
        return 0
    if not records:
        print("no tokens")
    for r in records:
        robots = ", ".join(r.robots) if r.robots is not None else "any robot"
        rate = f"  rate {r.rate:g}/s" if r.rate is not None else ""
        print(f"{r.id}  {r.subject}  roles {', '.join(r.roles)}  robots {robots}  "
              f"created {r.created}{rate}")
    return 0


def _remove(args: argparse.Namespace) -> int:
    store = _store(args)
    store.remove(args.id)
    print(f"token {args.id} removed from {store.where}")
    return 0
