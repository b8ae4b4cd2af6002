"""``slipkb token add|list|remove``: the tokens file of ``slipkb serve --tokens FILE``.

These edit the file directly (no service needed); a running service picks the change up
within a second. The secret of a new token is printed once, and only its hash is stored.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from slipkb.clients.cli.commands import add_command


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
    parser.add_argument("--tokens", type=Path, default=None, metavar="FILE",
                        help="the tokens file (default: $SLIPKB_TOKENS_FILE)")


def _path(args: argparse.Namespace) -> Path:
    from slipkb.ontology.errors import SlipkbError

    if args.tokens is not None:
        return Path(args.tokens)
    env = os.environ.get("SLIPKB_TOKENS_FILE")
    if not env:
        raise SlipkbError("which tokens file? give --tokens FILE or set SLIPKB_TOKENS_FILE")
    return Path(env)


def _split(text: str) -> list[str]:
    return [part.strip() for part in text.split(",") if part.strip()]


def _add(args: argparse.Namespace) -> int:
    from slipkb.service.access import TokenRecord, new_token, update_tokens

    path = _path(args)
    robots = None if args.robots is None else _split(args.robots)
    made: list[tuple[TokenRecord, str]] = []

    def add(records: list[TokenRecord]) -> list[TokenRecord]:
        made.append(new_token(args.subject, _split(args.roles), robots, rate=args.rate,
                              taken=[r.id for r in records]))
        return [*records, made[0][0]]

    update_tokens(path, add)
    record, secret = made[0]
    if args.json:
        print(json.dumps({**record.public(), "secret": secret}, indent=2))
        return 0
    bound = f", robots {', '.join(record.robots)}" if record.robots is not None else ""
    print(f"token {record.id} for {record.subject} (roles {', '.join(record.roles)}{bound}) "
          f"added to {path}")
    print(f"secret (shown once, only its hash is kept): {secret}")
    return 0


def _list(args: argparse.Namespace) -> int:
    from slipkb.service.access import read_tokens

    records = read_tokens(_path(args))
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
    from slipkb.ontology.errors import SlipkbError
    from slipkb.service.access import TokenRecord, read_tokens, update_tokens

    path = _path(args)
    read_tokens(path)  # a missing or malformed file is said as such, before any lock

    def remove(records: list[TokenRecord]) -> list[TokenRecord]:
        kept = [r for r in records if r.id != args.id]
        if len(kept) == len(records):
            known = ", ".join(r.id for r in records) or "none"
            raise SlipkbError(f"{path}: no token {args.id!r} (ids: {known})")
        return kept

    update_tokens(path, remove)
    print(f"token {args.id} removed from {path}")
    return 0
