"""The ``slipkb`` command."""

from slipkb.clients.cli.main import main

__all__ = ["main"]
