"""The Turtle text of one file as statements, each with the span of its predicates and objects.

:class:`Reader` is a small Turtle reader for :mod:`.textpatch`: it keeps where in the text every
statement, predicate and object is, which rdflib does not say, so that an edit can replace one
object's text and leave the rest of the file (comments, layout) as it was. It reads what the
knowledge base's files use (prefixes, qnames, literals, ``[ ... ]`` and ``( ... )``); on
anything else it raises :class:`Unsure` and the caller rewrites the whole file.
"""

from __future__ import annotations

import re
from bisect import bisect_right
from dataclasses import dataclass, field
from urllib.parse import urljoin

from rdflib.namespace import RDF, XSD
from rdflib.term import Literal, Node, URIRef

TOKEN = re.compile(
    r'''
    (?P<comment>\#[^\n]*)
  | (?P<string>(?:"""(?:[^"\\]|\\.|"(?!""))*"""|\'\'\'(?:[^'\\]|\\.|'(?!''))*\'\'\'
                |"(?:[^"\\\n]|\\.)*"|'(?:[^'\\\n]|\\.)*')
               (?:@[A-Za-z]+(?:-[A-Za-z0-9]+)*|\^\^(?:<[^<>"{}|^`\\\s]*>|[^\s\[\]()<>"';,\#]+))?)
  | (?P<iri><[^<>"{}|^`\\\s]*>)
  | (?P<open>[\[(])
  | (?P<close>[\])])
  | (?P<word>[^\s\[\]()<>"';,\#]+)
  | (?P<punct>[;,])
  | (?P<space>\s+)
  | (?P<other>.)
    ''',
    re.VERBOSE | re.DOTALL,
)
INTEGER = re.compile(r"[+-]?[0-9]+")
DECIMAL = re.compile(r"[+-]?[0-9]*\.[0-9]+")
DOUBLE = re.compile(r"[+-]?(?:[0-9]+\.[0-9]*|\.[0-9]+|[0-9]+)[eE][+-]?[0-9]+")
LOCAL = re.compile(r"(?:[A-Za-z0-9_](?:[A-Za-z0-9_.-]*[A-Za-z0-9_-])?)?")
ESCAPES = {"t": "\t", "b": "\b", "n": "\n", "r": "\r", "f": "\f", '"': '"', "'": "'", "\\": "\\"}


class Unsure(Exception):
    """The text or the difference is not one this module patches with certainty."""


@dataclass
class Tok:
    kind: str
    text: str
    start: int
    end: int


@dataclass
class Obj:
    """An object (or a subject) as written: a term, ``[ ... ]`` or ``( ... )``."""

    start: int
    end: int
    term: Node | None = None  # an IRI or a literal (rdf:nil for "()")
    plist: PList | None = None  # [ ... ]
    items: list[Obj] | None = None  # ( ... )
    label: bool = False  # _:x, which this module does not map onto the graph


@dataclass
class Item:
    """``verb object, object`` inside a statement or a ``[ ... ]``."""

    start: int
    end: int
    verb: URIRef
    objects: list[Obj]


@dataclass
class PList:
    items: list[Item] = field(default_factory=list)


@dataclass
class Statement:
    start: int
    end: int  # just after its "."
    subject: Obj
    plist: PList


@dataclass
class TextEdit:
    start: int
    end: int
    text: str
    order: int = 0  # among insertions at one place: objects before items before statements


# --- reading the text ------------------------------------------------------------------------


class Reader:
    """A Turtle reader of statement structure and spans, for text rdflib has parsed."""

    def __init__(self, text: str, base: str) -> None:
        self.text = text
        self.base = base
        self.prefixes: dict[str, str] = {}
        self.directives_end = -1  # just after the last @prefix / @base directive
        self.tokens: list[Tok] = []  # everything but spaces, comments included
        for match in TOKEN.finditer(text):
            kind = match.lastgroup or "other"
            if kind == "space":
                continue
            if kind == "other":
                raise Unsure(f"unexpected character {match.group()!r}")
            token, start = match.group(), match.start()
            trimmed = token.rstrip(".") if kind in ("word", "string") else token
            if kind == "string" and (trimmed.endswith(("'", '"', ">")) or "^^" not in trimmed):
                trimmed = token  # the dots were inside the literal, not after it
            if trimmed:
                self.tokens.append(Tok(kind, trimmed, start, start + len(trimmed)))
            for i in range(len(trimmed), len(token)):
                self.tokens.append(Tok("dot", ".", start + i, start + i + 1))
        self.starts = [t.start for t in self.tokens]
        self.code = [t for t in self.tokens if t.kind != "comment"]
        self.at = 0

    # tokens

    def peek(self) -> Tok | None:
        return self.code[self.at] if self.at < len(self.code) else None

    def take(self) -> Tok:
        token = self.peek()
        if token is None:
            raise Unsure("the text ends inside a statement")
        self.at += 1
        return token

    def expect(self, text: str) -> Tok:
        token = self.take()
        if token.text != text:
            raise Unsure(f"expected {text!r}, read {token.text!r}")
        return token

    def is_next(self, text: str) -> bool:
        token = self.peek()
        return token is not None and token.text == text and token.kind != "string"

    def after(self, position: int) -> int:
        """Where the first token (a comment too) at or after ``position`` starts."""
        i = bisect_right(self.starts, position - 1)
        return self.tokens[i].start if i < len(self.tokens) else len(self.text)

    # grammar

    def statements(self) -> list[Statement]:
        found: list[Statement] = []
        while self.peek() is not None:
            token = self.take()
            keyword = token.text.lower() if token.kind == "word" else ""
            if keyword in ("@prefix", "prefix"):
                name, iri = self.take(), self.take()
                if not name.text.endswith(":") or iri.kind != "iri":
                    raise Unsure("a prefix directive of an unexpected form")
                self.prefixes[name.text[:-1]] = self.iri(iri.text)
                end = self.expect(".").end if keyword == "@prefix" else iri.end
                self.directives_end = end
                continue
            if keyword in ("@base", "base"):
                iri = self.take()
                self.base = self.iri(iri.text)
                self.directives_end = self.expect(".").end if keyword == "@base" else iri.end
                continue
            self.at -= 1
            subject = self.object()
            plist = PList() if subject.plist is not None and self.is_next(".") else self.plist()
            dot = self.expect(".")
            found.append(Statement(subject.start, dot.end, subject, plist))
        return found

    def plist(self) -> PList:
        plist = PList()
        while True:
            token = self.take()
            verb = RDF.type if token.text == "a" and token.kind == "word" else self.term(token)
            if not isinstance(verb, URIRef):
                raise Unsure(f"not a predicate: {token.text!r}")
            objects = [self.object()]
            while self.is_next(","):
                self.take()
                objects.append(self.object())
            plist.items.append(Item(token.start, objects[-1].end, verb, objects))
            if not self.is_next(";"):
                return plist
            while self.is_next(";"):
                self.take()
            if self.is_next(".") or self.is_next("]"):
                return plist

    def object(self) -> Obj:
        token = self.take()
        if token.kind == "open" and token.text == "[":
            plist = PList() if self.is_next("]") else self.plist()
            return Obj(token.start, self.expect("]").end, plist=plist)
        if token.kind == "open":
            items = []
            while not self.is_next(")"):
                items.append(self.object())
            end = self.expect(")").end
            if not items:
                return Obj(token.start, end, term=RDF.nil)
            return Obj(token.start, end, items=items)
        if token.kind == "word" and token.text.startswith("_:"):
            return Obj(token.start, token.end, label=True)
        return Obj(token.start, token.end, term=self.term(token))

    def term(self, token: Tok) -> Node:
        if token.kind == "iri":
            return URIRef(self.iri(token.text))
        if token.kind == "string":
            return self.literal(token.text)
        if token.kind != "word":
            raise Unsure(f"not a term: {token.text!r}")
        text = token.text
        for pattern, datatype in ((INTEGER, XSD.integer), (DECIMAL, XSD.decimal)):
            if pattern.fullmatch(text):
                return Literal(text, datatype=datatype)
        if DOUBLE.fullmatch(text):
            return Literal(text, datatype=XSD.double)
        if text in ("true", "false"):
            return Literal(text, datatype=XSD.boolean)
        return URIRef(self.pname(text))

    def pname(self, text: str) -> str:
        prefix, colon, local = text.partition(":")
        if not colon or prefix not in self.prefixes:
            raise Unsure(f"not a prefixed name of this file: {text!r}")
        return self.prefixes[prefix] + re.sub(r"\\(.)", r"\1", local)

    def iri(self, text: str) -> str:
        inner = text[1:-1]
        if "\\" in inner:
            raise Unsure("an escaped IRI")
        # As the loader resolves it (an absolute IRI is kept as written).
        if re.match(r"[A-Za-z][A-Za-z0-9+.-]*:", inner):
            return inner
        return urljoin(self.base, inner)

    def literal(self, text: str) -> Literal:
        quote = text[:3] if text[:3] in ('"""', "'''") else text[0]
        close = text.rindex(quote)
        body, suffix = text[len(quote) : close], text[close + len(quote) :]
        value = re.sub(r"\\(u[0-9A-Fa-f]{4}|U[0-9A-Fa-f]{8}|.)", unescape, body, flags=re.DOTALL)
        if suffix.startswith("@"):
            return Literal(value, lang=suffix[1:])
        if suffix.startswith("^^"):
            kind = suffix[2:]
            datatype = self.iri(kind) if kind.startswith("<") else self.pname(kind)
            return Literal(value, datatype=URIRef(datatype))
        return Literal(value)


def unescape(match: re.Match[str]) -> str:
    code = match.group(1)
    if code[0] in "uU" and len(code) > 1:
        return chr(int(code[1:], 16))
    if code not in ESCAPES:
        raise Unsure(f"an unknown escape \\{code}")
    return ESCAPES[code]
