"""Options that several command modules take: the service's URL and token, ``--sensors``,
seconds.

Kept apart from the commands so that none of them imports another one for an option.
"""

from __future__ import annotations

import argparse
import math
import os

DEFAULT_URL = "http://127.0.0.1:8000"


def default_url() -> str:
    """The service the client verbs talk to: ``$SLIPKB_URL`` or :data:`DEFAULT_URL`."""
    return os.environ.get("SLIPKB_URL", DEFAULT_URL)


def shared_store_url(url: str, said: str) -> str:
    """``url`` when it names a PostgreSQL database; a clear error naming where it came from
    (``said``: ``--store`` or ``SLIPKB_STORE``) otherwise."""
    from slipkb.ontology.errors import SlipkbError
    from slipkb.service.replicas.database import is_store_url

    if not is_store_url(url):
        raise SlipkbError(f"{said} {url!r} is not a PostgreSQL URL; expected "
                          "postgresql://USER@HOST[:PORT]/DATABASE")
    return url


def add_url(parser: argparse.ArgumentParser) -> None:
    """Add ``--url`` (default: :func:`default_url`, read when the parser is built) and
    ``--token``."""
    parser.add_argument(
        "--url",
        default=default_url(),
        help=f"the service (default: $SLIPKB_URL or {DEFAULT_URL})",
    )
    add_token(parser)


def add_token(parser: argparse.ArgumentParser) -> None:
    """Add ``--token`` (default: ``$SLIPKB_TOKEN``, read by the client when it is made)."""
    parser.add_argument(
        "--token",
        default=None,
        metavar="SECRET",
        help="the token sent as Authorization: Bearer (default: $SLIPKB_TOKEN); a service "
        "without tokens ignores it",
    )


def parse_sensors(text: str | None) -> list[str] | None:
    """``--sensors`` value: None (all), ``''``/``none`` (no sensor), or a comma list."""
    if text is None:
        return None
    if text.strip().lower() in ("", "none"):
        return []
    return [s.strip() for s in text.split(",") if s.strip()]


def positive_seconds(text: str) -> float:
    """An argparse type: a finite number of seconds > 0 (NaN would never end a run)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a finite number of seconds > 0")
    return value
