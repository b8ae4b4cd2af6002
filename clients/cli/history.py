"""``slipkb kb ...``: a served knowledge base's history and its edits.

* ``kb init DIR``                       a copy of the packaged knowledge base to serve and edit
* ``kb log``, ``kb show N``, ``kb diff`` the history: from a service (``--url``), or offline
  from a directory's own (``--kb DIR``, read beside a service that serves it); ``kb diff
  --kb A --kb B`` compares two directories
* ``kb export --store URL DIR``       a shared store's history as a git repository in DIR
* ``kb set-rank``, ``kb set-param``, ``kb put``, ``kb rollback``  edits through the service,
  each a new revision once it passes the gate, with ``--dry-run`` to see the impact only

A write prints its impact (decisions, robots, decision cases, files) and the new revision and
ETag. It is made against the revision fetched just before it, so a change that came in between
is refused (412: run it again) rather than overwritten. A rejected change prints every located
problem and exits 2, as every error of slipkb does.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from pathlib import Path
from typing import Any

from slipkb.clients.cli.commands import add_command
from slipkb.clients.cli.options import add_token, add_url, default_url, shared_store_url
from slipkb.clients.cli.render import (
    edit_outcome,
    impact_lines,
    kb_diff,
    revision_lines,
    revision_log,
)

#: What ``kb init`` copies of the packaged knowledge base: (folder, pattern).
_INIT_FILES = (
    ("ontology", "*.ttl"), ("ontology", "catalog-v001.xml"), ("rules", "*.lp"), ("rules", "*.toml")
)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    kb = add_command(sub, "kb")
    verbs = kb.add_subparsers(dest="kb_command", metavar="ACTION", required=True)

    init = verbs.add_parser("init", help="copy the packaged knowledge base into a new folder")
    init.add_argument("dir", type=Path, metavar="DIR", help="a new or empty folder")
    init.set_defaults(func=_init)

    log = verbs.add_parser("log", help="the revisions, newest first")
    log.add_argument("--limit", type=_positive_int, default=50, help="at most N (default 50)")
    log.add_argument("--before", type=_positive_int, default=None, metavar="N",
                     help="revisions below N (the next page)")
    _read_options(log)
    log.set_defaults(func=_log)

    show = verbs.add_parser("show", help="one revision: who, when, why, its file and decision diff")
    show.add_argument("revision", type=_positive_int, metavar="N")
    _read_options(show, strategy=True)
    show.set_defaults(func=_show)

    diff = verbs.add_parser(
        "diff", help="files and decisions that differ: two revisions, or two directories",
        description="kb diff REV_A REV_B (--url or one --kb DIR's history), or kb diff --kb A "
        "--kb B (two knowledge-base directories, offline)",
    )
    diff.add_argument("revisions", type=_revision_number, nargs="*", metavar="REV",
                      help="two revision numbers (0: the empty knowledge base)")
    _read_options(diff, strategy=True, dirs=True)
    diff.set_defaults(func=_diff)

    export = verbs.add_parser(
        "export", help="write a shared store's history into a git repository (one commit each)",
        description="kb export --store URL DIR: every revision of the shared store as a commit "
        "of DIR's main branch (git -C DIR log reads it); run again to add the new ones",
    )
    export.add_argument("--store", default=None, metavar="URL",
                        help="the shared store, postgresql://USER@HOST/DB (default: "
                        "$SLIPKB_STORE)")
    export.add_argument("dir", type=Path, metavar="DIR",
                        help="a new or empty folder, or one an earlier export made")
    export.add_argument("--json", action="store_true", help="print the revisions added as JSON")
    export.set_defaults(func=_export)

    rollback = verbs.add_parser("rollback", help="a new revision with the content of revision N")
    rollback.add_argument("revision", type=_positive_int, metavar="N")
    _write_options(rollback)
    rollback.set_defaults(func=_rollback)

    set_rank = verbs.add_parser(
        "set-rank", help="rank a detector for a motion context, or a controller for a task context"
    )
    set_rank.add_argument("component", metavar="COMPONENT",
                          help="a detector or a controller, e.g. force_slip_detector")
    set_rank.add_argument("context", metavar="CONTEXT",
                          help="its motion context (a detector) or task context (a controller)")
    set_rank.add_argument("rank", type=_positive_int, metavar="RANK", help="1 is the best")
    set_rank.add_argument("--also", nargs=2, action="append", default=[],
                          metavar=("COMPONENT", "RANK"),
                          help="rank another component for the same context in the same "
                          "revision (a swap: `set-rank A hold 1 --also B 3`); repeatable")
    set_rank.add_argument("--source", default=None,
                          help="where the rank comes from (replaces the ranking's provenance)")
    _write_options(set_rank)
    set_rank.set_defaults(func=_set_rank)

    set_param = verbs.add_parser("set-param", help="set a parameter of a detector or controller")
    set_param.add_argument("component", metavar="COMPONENT", help="e.g. force_slip_detector")
    set_param.add_argument("name", metavar="NAME", help="e.g. threshold")
    set_param.add_argument("value", metavar="VALUE",
                           help="JSON (2.5, true, [1, 0, 0]); anything else is a string")
    _write_options(set_param)
    set_param.set_defaults(func=_set_param)

    put = verbs.add_parser("put", help="write one file of the knowledge base from a local file")
    put.add_argument("path", metavar="PATH", help="e.g. ontology/care_o_bot3.ttl")
    put.add_argument("file", type=Path, metavar="FILE", help="its new content ('-': stdin)")
    _write_options(put)
    put.set_defaults(func=_put)


def _read_options(
    parser: argparse.ArgumentParser, *, strategy: bool = False, dirs: bool = False
) -> None:
    # --url without a default here: --kb and --url exclude each other, so a given one must
    # be told from the default.
    parser.add_argument("--url", default=None,
                        help="the service (default: $SLIPKB_URL or http://127.0.0.1:8000)")
    add_token(parser)
    if dirs:
        parser.add_argument("--kb", type=Path, action="append", default=None, metavar="DIR",
                            help="read DIR's history offline; twice: compare two directories")
    else:
        parser.add_argument("--kb", type=Path, default=None, metavar="DIR",
                            help="read DIR's history offline (beside a service serving it)")
    if strategy:
        parser.add_argument("--strategy", default=None,
                            help="offline: compare decisions under this strategy (default: "
                            "ranked); a service compares under its own")
    parser.add_argument("--json", action="store_true", help="print JSON")


def _write_options(parser: argparse.ArgumentParser) -> None:
    add_url(parser)
    parser.add_argument("--dry-run", action="store_true",
                        help="check the change and print its impact; change nothing")
    parser.add_argument("-m", "--message", default="", help="why: kept in the history")
    parser.add_argument("--author", default=os.environ.get("USER") or None,
                        help="who makes the change (default: $USER)")
    parser.add_argument("--json", action="store_true", help="print the outcome as JSON")


def _positive_int(text: str) -> int:
    value = _revision_number(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a whole number >= 1")
    return value


def _revision_number(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a whole number >= 0")
    return value


def _dump(data: Any) -> None:
    print(json.dumps(data, indent=2, sort_keys=True))


def _print(lines: list[str]) -> None:
    print("\n".join(lines))


# --- init ----------------------------------------------------------------------------------


def copy_kb_to(target: Path, source: Path | None, what: str) -> int:
    """Copy the knowledge base ``source`` (None: the packaged one) into ``target``, which must
    be new or empty (``what`` names the command in the refusal); returns the files copied.

    Raises:
        SlipkbError: ``target`` exists and is not an empty folder (nothing is written).
    """
    from slipkb.ontology.errors import SlipkbError
    from slipkb.service.kb.paths import kb_paths

    if target.exists() and (not target.is_dir() or any(target.iterdir())):
        raise SlipkbError(
            f"{target} is not an empty folder: {what} makes a new knowledge base and "
            "never writes into an existing one; give a new or empty folder"
        )
    shipped = kb_paths(source)
    folders = {"ontology": shipped.ontology_dir, "rules": shipped.rules_dir}
    copied = 0
    for folder, pattern in _INIT_FILES:
        (target / folder).mkdir(parents=True, exist_ok=True)
        for path in sorted(folders[folder].glob(pattern)):
            shutil.copyfile(path, target / folder / path.name)
            copied += 1
    return copied


def _init(args: argparse.Namespace) -> int:
    target: Path = args.dir
    copied = copy_kb_to(target, None, "`slipkb kb init`")
    print(
        f"{target}: the packaged knowledge base, {copied} files; serve it with "
        f"`slipkb serve --kb {target}` (that makes it revision 1 of its history), then edit it "
        "with `slipkb kb set-rank`, `set-param` or `put`"
    )
    return 0


# --- export ---------------------------------------------------------------------------------


def _export(args: argparse.Namespace) -> int:
    from slipkb.ontology.errors import SlipkbError
    from slipkb.service.replicas.export import export

    url, said = args.store, "--store"
    if url is None:
        url, said = os.environ.get("SLIPKB_STORE"), "SLIPKB_STORE"
    if not url:
        raise SlipkbError("which store? give --store postgresql://USER@HOST[:PORT]/DATABASE "
                          "(or set SLIPKB_STORE, as for slipkb serve)")
    added = export(shared_store_url(url, said), args.dir)
    if args.json:
        _dump({"dir": str(args.dir), "added": [r.to_json() for r in added]})
    elif added:
        print(f"{args.dir}: revisions {added[0].number} to {added[-1].number} exported "
              f"({len(added)} commits); read them with `git -C {args.dir} log`")
    else:
        print(f"{args.dir}: up to date, nothing to export")
    return 0


# --- reading the history -------------------------------------------------------------------


def _offline(args: argparse.Namespace) -> Path | None:
    """The --kb DIR to read offline, or None to ask the service; refuses both at once."""
    from slipkb.ontology.errors import SlipkbError

    kb = args.kb[0] if isinstance(args.kb, list) and len(args.kb) == 1 else args.kb
    if kb is not None and args.url is not None:
        raise SlipkbError(
            "--kb and --url exclude each other: --kb DIR reads DIR's history offline, --url "
            "asks a service"
        )
    if kb is None and getattr(args, "strategy", None) is not None:
        raise SlipkbError(
            "--strategy is for reading offline (--kb DIR): a service compares decisions under "
            "the strategy it runs"
        )
    return Path(kb) if kb is not None else None


def _client(args: argparse.Namespace) -> Any:
    from slipkb.clients.planner import PlannerClient

    # An edit answers once the gate has checked it: the sandbox's 30 s budget for the checks
    # (HermiT's among them), on a busy machine; the planner client's 5 s is for decisions.
    return PlannerClient(args.url or default_url(), token=args.token, timeout=60.0)


def _strategy(args: argparse.Namespace) -> str:
    """The strategy asked for, else the default that the knowledge base declares."""
    if args.strategy:
        return str(args.strategy)
    from slipkb.ontology.errors import KnowledgeBaseError
    from slipkb.service.engine.strategies import read_strategies
    from slipkb.service.kb.paths import kb_paths

    try:
        kb = getattr(args, "kb", None)
        if isinstance(kb, list):  # `kb diff --kb A --kb B`: the newer folder's default
            kb = kb[-1] if kb else None
        return read_strategies(kb_paths(kb).rules_dir).default
    except KnowledgeBaseError:
        return "ranked"  # the comparison then names what is wrong with the files


def _log(args: argparse.Namespace) -> int:
    kb = _offline(args)
    if kb is None:
        with _client(args) as client:
            page = client.revisions(before=args.before, limit=args.limit)
        revisions = [dict(r.raw) for r in page.revisions]
        data = {"kb_revision": page.kb_revision, "revisions": revisions,
                "next_before": page.next_before}
    else:
        from slipkb.service.kb.revisions import GitRevisionStore

        store = GitRevisionStore.read(kb)
        try:
            head = store.head().number
            revisions = [r.to_json() for r in store.log(before=args.before, limit=args.limit)]
        finally:
            store.close()
        last = revisions[-1]["kb_revision"] if revisions else None
        data = {"kb_revision": head, "revisions": revisions,
                "next_before": last if isinstance(last, int) and last > 1 else None}
    if args.json:
        _dump(data)
        return 0
    _print(revision_log(revisions))
    if data["next_before"] is not None:
        print(f"(older: --before {data['next_before']})")
    return 0


def _show(args: argparse.Namespace) -> int:
    kb = _offline(args)
    if kb is None:
        with _client(args) as client:
            data = dict(client.revision(args.revision).raw)
    else:
        from slipkb.service.editing.history import compare_revisions
        from slipkb.service.kb.revisions import GitRevisionStore

        store = GitRevisionStore.read(kb)
        try:
            revision = store.get(args.revision)
            diff = compare_revisions(store, args.revision - 1, args.revision, _strategy(args))
        finally:
            store.close()
        data = {**revision.to_json(), "diff": diff}
    if args.json:
        _dump(data)
    else:
        _print(revision_lines(data))
    return 0


def _diff(args: argparse.Namespace) -> int:
    from slipkb.ontology.errors import SlipkbError

    dirs: list[Path] = list(args.kb or [])
    revisions: list[int] = list(args.revisions)
    if len(dirs) == 2 and not revisions:
        if args.url is not None:
            raise SlipkbError("--kb A --kb B compares two directories offline; drop --url")
        from slipkb.service.editing.history import compare_dirs

        data: dict[str, Any] = compare_dirs(dirs[0], dirs[1], _strategy(args))
    elif len(dirs) <= 1 and len(revisions) == 2:
        kb = _offline(args)
        if kb is None:
            with _client(args) as client:
                data = dict(client.kb_diff(revisions[0], revisions[1]).raw)
        else:
            from slipkb.service.editing.history import compare_revisions
            from slipkb.service.kb.revisions import GitRevisionStore

            store = GitRevisionStore.read(kb)
            try:
                for number in revisions:
                    if number:
                        store.get(number)  # a revision that is not there: a clear message
                data = compare_revisions(store, revisions[0], revisions[1], _strategy(args))
            finally:
                store.close()
    else:
        raise SlipkbError(
            "kb diff compares two revisions (kb diff REV_A REV_B, from --url or one --kb DIR's "
            "history) or two directories (kb diff --kb A --kb B); got "
            f"{len(revisions)} revision(s) and {len(dirs)} --kb"
        )
    if args.json:
        _dump(data)
        return 0
    if "from" in data:
        print(f"from {data['from']} to {data['to']}")
    _print(kb_diff(data))
    return 0


# --- edits -----------------------------------------------------------------------------------


def _write(args: argparse.Namespace, make: Any) -> int:
    """Run ``make(client, options)`` (a write of the client) and print its outcome.

    The write is made against the ETag fetched just before it (``etag=None``), so a change
    that comes in between is refused (412), never overwritten.
    """
    from slipkb.clients.errors import ChangeConflict, ChangeRejected
    from slipkb.ontology.errors import SlipkbError

    options = {"etag": None, "message": args.message, "dry_run": args.dry_run,
               "author": args.author}
    try:
        with _client(args) as client:
            outcome = make(client, options)
    except ChangeRejected as exc:
        # What the change would have done helps to fix it; the problems go to stderr (exit 2).
        if args.json:
            _dump(exc.problem)
        elif exc.impact is not None:
            print("the change would do:")
            _print(impact_lines(exc.impact))
        raise
    except ChangeConflict as exc:
        now = f" (it is at {exc.current_etag} now)" if exc.current_etag else ""
        raise SlipkbError(
            f"someone else changed the knowledge base first{now}; nothing changed: run the "
            "command again to make the change on the newest revision"
        ) from exc
    if args.json:
        _dump({**outcome.raw, "etag": outcome.etag})
    else:
        _print(edit_outcome(outcome.raw, outcome.etag))
    return 0


def _rollback(args: argparse.Namespace) -> int:
    return _write(args, lambda client, options: client.rollback(args.revision, **options))


def _set_rank(args: argparse.Namespace) -> int:
    from slipkb.ontology.errors import SlipkbError

    ranks = [(args.component, args.rank)]
    for component, rank in args.also:
        try:
            ranks.append((component, _positive_int(rank)))
        except argparse.ArgumentTypeError as exc:
            raise SlipkbError(f"--also {component} {rank}: {exc}") from None

    def make(client: Any, options: dict[str, Any]) -> Any:
        detectors = sorted(d["name"] for d in client.detectors())
        controllers = sorted(c["name"] for c in client.controllers())
        changes = []
        for component, rank in ranks:
            if component in detectors:
                change = {"op": "set_detector_rank", "detector": component,
                          "motion": args.context, "rank": rank}
            elif component in controllers:
                change = {"op": "set_controller_rank", "controller": component,
                          "task": args.context, "rank": rank}
            else:
                raise SlipkbError(
                    f"unknown component {component!r}: not a detector (valid: "
                    f"{', '.join(detectors)}) nor a controller (valid: "
                    f"{', '.join(controllers)}) of the served knowledge base"
                )
            if args.source is not None:
                change["source"] = args.source
            changes.append(change)
        return client.change(changes, **options)

    return _write(args, make)


def _set_param(args: argparse.Namespace) -> int:
    try:
        value = json.loads(args.value, parse_constant=_no_constant)
    except ValueError:
        value = args.value  # not JSON: the text itself, so `threshold 2.5` and `mode fast` work
    change = {"op": "set_parameter", "component": args.component, "name": args.name,
              "value": value}
    return _write(args, lambda client, options: client.change([change], **options))


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is no JSON number")  # NaN and Infinity: the text, as a string


def _put(args: argparse.Namespace) -> int:
    from slipkb.ontology.errors import SlipkbError

    try:
        content = sys.stdin.buffer.read() if str(args.file) == "-" else args.file.read_bytes()
    except OSError as exc:
        raise SlipkbError(f"cannot read {args.file}: {exc.strerror or exc}") from exc
    return _write(args, lambda client, options: client.put_file(args.path, content, **options))
