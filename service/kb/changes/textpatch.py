"""Write an edited graph back as a small patch of its file's own text, comments kept.

:func:`patch_text` reads the Turtle text of a file with :class:`.turtle_text.Reader`, which
keeps the span of every statement, predicate and object, maps what it read onto the file's
graph before the edits (blank nodes by their content), and turns the difference between that
graph and the edited one into text edits:

* a triple whose object changed (one object of a subject and predicate replaced by one new
  object: a rank, a count, a parameter's value, a source) has that object's text replaced,
  inside its subject's statement, or inside the blank node (a parameter) that holds it;
* a triple added to a subject that stays is a new ``pred obj`` at the end of its statement
  (or a new ``, obj`` after the predicate's other objects); a triple removed is cut out with
  its separator, and its line when it had one to itself;
* a new named subject is a new statement in the file's style, with the file's prefixes,
  after the statement most like it (the same class, the most objects in common), else at
  the end of the file; a removed one has its statement's lines deleted.

Anything else (a statement about a blank node, a ``_:label``, a subject with no statement
left, text the parser does not follow) is not guessed at: :func:`patch_text` returns None
and the caller re-serializes the whole file. So does any patch whose text does not parse
back to exactly the edited graph (checked with :func:`rdflib.compare.isomorphic`).
"""

from __future__ import annotations

from bisect import bisect_right
from collections import Counter
from collections.abc import Mapping

from rdflib import Graph
from rdflib.compare import isomorphic
from rdflib.namespace import RDF, XSD
from rdflib.term import BNode, Literal, Node, URIRef
from slipkb.service.kb.changes.turtle_text import (
    DECIMAL,
    DOUBLE,
    INTEGER,
    LOCAL,
    Item,
    Obj,
    PList,
    Reader,
    Statement,
    TextEdit,
    Unsure,
)

#: A new statement is written on one line, like the one it is placed after, up to this width.
LINE_WIDTH = 100

# --- the patch -------------------------------------------------------------------------------


def patch_text(
    text: str,
    base: str,
    before: Graph,
    after: Graph,
    known_prefixes: Mapping[str, str],
) -> str | None:
    """``text`` (whose graph is ``before``) changed as little as makes its graph ``after``.

    Args:
        text: The file's text; rdflib parses it (with ``base``) to ``before``.
        base: The base IRI the file is parsed with.
        before: The file's graph before the edits.
        after: The edited graph. Blank nodes that survive the edits are the same nodes in
            both graphs (the graph is edited in place), which is what maps them to the text.
        known_prefixes: Prefixes a new statement may add to the file (``dcterms``) when the
            file binds none for a namespace it then needs.

    Returns:
        The patched text, verified to parse (with ``base``) to a graph isomorphic to
        ``after``; or None when the difference is not one this module patches with
        certainty, and the caller should write the whole graph.
    """
    try:
        patched = _Patch(text, base, before, after, known_prefixes).run()
    except Unsure:
        return None
    except (ValueError, IndexError, KeyError):
        # Text this reader misreads (it follows rdflib, but is no full parser) is a file
        # written whole, never a failed edit.
        return None
    check = Graph(bind_namespaces="none")
    try:
        check.parse(data=patched, format="turtle", publicID=base)
    except Exception:  # rdflib raises BadSyntax and assorted others
        return None
    return patched if same_graph(check, after) else None


def same_graph(first: Graph, second: Graph) -> bool:
    """Whether two graphs are the same up to the names of their blank nodes.

    Blank nodes that form trees (each referred to once at most, the form ``[ ... ]`` and
    ``( ... )`` write) are compared by their content, which is fast; other graphs by
    :func:`rdflib.compare.isomorphic`.
    """
    forms = _tree_form(first), _tree_form(second)
    if forms[0] is None or forms[1] is None:
        return isomorphic(first, second)
    return forms[0] == forms[1]


def _tree_form(graph: Graph) -> Counter[tuple[str, ...]] | None:
    """The triples with blank nodes replaced by their content, or None if they are no trees."""
    referred = Counter(o for _, _, o in graph if isinstance(o, BNode))
    if any(count > 1 for count in referred.values()):
        return None
    keys: dict[Node, str] = {}

    def key(node: Node, path: frozenset[Node]) -> str | None:
        if not isinstance(node, BNode):
            return node.n3()
        if node in keys:
            return keys[node]
        if node in path or len(path) > 256:
            return None  # a cycle
        inner = []
        for p, o in graph.predicate_objects(node):
            text = key(o, path | {node})
            if text is None:
                return None
            inner.append(f"{p.n3()} {text}")
        keys[node] = "[" + ";".join(sorted(inner)) + "]"
        return keys[node]

    form: Counter[tuple[str, ...]] = Counter()
    # A statement about a blank node nothing refers to: the root of a tree of its own.
    for root in {s for s in graph.subjects() if isinstance(s, BNode) and s not in referred}:
        text = key(root, frozenset())
        if text is None:
            return None
        form[("root", text)] += 1
    for s, p, o in graph:
        if isinstance(s, BNode):
            continue
        text = key(o, frozenset())
        if text is None:
            return None
        form[(s.n3(), p.n3(), text)] += 1
    if any(isinstance(n, BNode) and n not in keys for n in referred):
        return None  # blank nodes in a cycle that nothing outside refers to
    return form


class _Patch:
    def __init__(
        self,
        text: str,
        base: str,
        before: Graph,
        after: Graph,
        known_prefixes: Mapping[str, str],
    ) -> None:
        self.text = text
        self.before, self.after = before, after
        self.before_nodes = set(before.all_nodes())
        self.reader = Reader(text, base)
        self.statements = self.reader.statements()
        self.prefixes = dict(self.reader.prefixes)
        self.known = {p: ns for p, ns in known_prefixes.items() if p not in self.prefixes}
        self.new_prefixes: dict[str, str] = {}
        self.edits: list[TextEdit] = []
        # Where each triple of `before` is written, and the text of each blank node.
        self.at: dict[tuple[Node, Node, Node], tuple[PList, Item, Obj]] = {}
        self.blank: dict[Node, Obj] = {}
        self.of: dict[Node, list[Statement]] = {}
        self._keys: dict[Node, str] = {}
        for statement in self.statements:
            subject = statement.subject.term
            if isinstance(subject, URIRef):
                self.of.setdefault(subject, []).append(statement)
                self.locate(subject, statement.plist)
            # A statement about a blank node is left unmapped: a change there is unsure.

    # mapping the text onto `before`

    def locate(self, node: Node, plist: PList) -> None:
        for item in plist.items:
            for obj in item.objects:
                if obj.term is not None and obj.items is None:
                    target: Node = obj.term
                    if (node, item.verb, target) not in self.before:
                        raise Unsure(f"the text says {target} where the graph does not")
                else:
                    key = self.text_key(obj)
                    target = next(
                        (
                            b
                            for b in self.before.objects(node, item.verb)
                            if isinstance(b, BNode)
                            and b not in self.blank
                            and self.graph_key(b) == key
                        ),
                        BNode(),
                    )
                    if target not in self.before_nodes:
                        raise Unsure("a blank node of the text is not in the graph")
                    self.blank[target] = obj
                    if obj.plist is not None:
                        self.locate(target, obj.plist)
                self.at[(node, item.verb, target)] = (plist, item, obj)

    def text_key(self, obj: Obj) -> str:
        if obj.label:
            raise Unsure("a labelled blank node")
        if obj.plist is not None:
            inner = (
                f"{i.verb.n3()} {self.text_key(o)}" for i in obj.plist.items for o in i.objects
            )
            return "[" + ";".join(sorted(inner)) + "]"
        if obj.items is not None:
            key = RDF.nil.n3()
            for item in reversed(obj.items):
                parts = [f"{RDF.first.n3()} {self.text_key(item)}", f"{RDF.rest.n3()} {key}"]
                key = "[" + ";".join(sorted(parts)) + "]"
            return key
        assert obj.term is not None
        return obj.term.n3()

    def graph_key(self, node: Node, depth: int = 0) -> str:
        if not isinstance(node, BNode):
            return node.n3()
        if node not in self._keys:
            if depth > 64:
                raise Unsure("blank nodes nested too deep (a cycle?)")
            inner = (
                f"{p.n3()} {self.graph_key(o, depth + 1)}"
                for p, o in self.before.predicate_objects(node)
            )
            self._keys[node] = "[" + ";".join(sorted(inner)) + "]"
        return self._keys[node]

    # the difference

    def run(self) -> str:
        before, after = set(self.before), set(self.after)
        removed, added = before - after, after - before
        old_blank = {n for t in before for n in (t[0], t[2]) if isinstance(n, BNode)}
        new_blank = {n for t in after for n in (t[0], t[2]) if isinstance(n, BNode)}
        changes: dict[Node, tuple[set[tuple[Node, Node]], set[tuple[Node, Node]]]] = {}
        for (s, p, o), cut in [*((t, True) for t in removed), *((t, False) for t in added)]:
            if isinstance(s, BNode) and s not in (new_blank if cut else old_blank):
                continue  # inside an object written or cut as a whole
            changes.setdefault(s, (set(), set()))[0 if cut else 1].add((p, o))
        new_subjects = []
        for subject in sorted(changes, key=lambda n: (isinstance(n, BNode), str(n))):
            gone, new = changes[subject]
            if isinstance(subject, URIRef) and (subject, None, None) not in self.before:
                new_subjects.append(subject)
            elif isinstance(subject, URIRef) and (subject, None, None) not in self.after:
                self.remove_subject(subject, gone)
            elif isinstance(subject, URIRef):
                self.change(subject, [s.plist for s in self.of.get(subject, [])], gone, new)
            elif subject in self.blank and self.blank[subject].plist is not None:
                plist = self.blank[subject].plist
                assert plist is not None
                self.change(subject, [plist], gone, new)
            else:
                raise Unsure(f"a change of a blank node not written as [ ... ]: {subject}")
        self.add_subjects(new_subjects)
        if self.new_prefixes:
            self.add_prefixes()
        return self.apply()

    def change(
        self,
        node: Node,
        plists: list[PList],
        gone: set[tuple[Node, Node]],
        new: set[tuple[Node, Node]],
    ) -> None:
        """Replace, cut and add the objects of ``node`` that changed, inside its text."""
        if not plists:
            raise Unsure(f"{node} has no statement to change")
        cut: list[tuple[PList, Item, Obj]] = []
        added: list[tuple[URIRef, Node]] = []
        for predicate in sorted({p for p, _ in gone | new}, key=str):
            olds = sorted((o for p, o in gone if p == predicate), key=str)
            news = sorted((o for p, o in new if p == predicate), key=str)
            spots = [s for s in (self.at.get((node, predicate, o)) for o in olds) if s]
            if len(spots) != len(olds):
                raise Unsure(f"a triple of {node} that is not written in its statement")
            if len(olds) == 1 and len(news) == 1:
                obj = spots[0][2]
                self.edits.append(TextEdit(obj.start, obj.end, self.obj_text(news[0])))
                continue
            cut.extend(spots)
            added.extend((URIRef(str(predicate)), o) for o in news)
        self.cut(plists, cut)
        self.insert(plists, cut, added)

    def cut(self, plists: list[PList], cut: list[tuple[PList, Item, Obj]]) -> None:
        gone = {id(obj) for _, _, obj in cut}
        for plist in plists:
            items = plist.items
            kept_items = [i for i in items if any(id(o) not in gone for o in i.objects)]
            if not kept_items:
                if any(id(o) in gone for i in items for o in i.objects):
                    raise Unsure("every triple of a statement cut, the subject kept")
                continue
            last = items.index(kept_items[-1])
            for index, item in enumerate(items):
                if item in kept_items:
                    self.cut_objects(item, gone)
                elif index < last:
                    self.cut_span(item.start, item.end, ";")
            if last < len(items) - 1:
                # The items after the last one kept go with the ";" before them.
                self.edits.append(TextEdit(kept_items[-1].end, items[-1].end, ""))

    def cut_objects(self, item: Item, gone: set[int]) -> None:
        kept = [o for o in item.objects if id(o) not in gone]
        last = item.objects.index(kept[-1])
        for index, obj in enumerate(item.objects):
            if id(obj) in gone and index < last:
                self.cut_span(obj.start, obj.end, ",")
        if last < len(item.objects) - 1:
            self.edits.append(TextEdit(kept[-1].end, item.objects[-1].end, ""))

    def cut_span(self, start: int, end: int, separator: str) -> None:
        """Cut ``text[start:end]`` with the ``separator`` after it (its line, if its own)."""
        reader, text = self.reader, self.text
        sep_end = end
        for token in reader.code[bisect_right([t.start for t in reader.code], end - 1) :]:
            if token.text != separator or token.kind != "punct":
                break
            sep_end = token.end
        if sep_end == end:
            raise Unsure(f"no {separator!r} after the text cut")
        line_start = text.rfind("\n", 0, start) + 1
        line_end = text.find("\n", sep_end)
        line_end = len(text) if line_end < 0 else line_end
        rest_blank = not text[sep_end:line_end].strip()
        if rest_blank and not text[line_start:start].strip():
            self.edits.append(TextEdit(line_start, min(line_end + 1, len(text)), ""))
        elif rest_blank:
            previous = max(t.end for t in reader.code if t.end <= start)
            self.edits.append(TextEdit(previous, sep_end, ""))
        else:
            self.edits.append(TextEdit(start, reader.after(sep_end), ""))

    def insert(
        self,
        plists: list[PList],
        cut: list[tuple[PList, Item, Obj]],
        added: list[tuple[URIRef, Node]],
    ) -> None:
        gone = {id(obj) for _, _, obj in cut}
        at_item: dict[int, list[str]] = {}
        at_plist: list[str] = []
        items = {id(i): i for pl in plists for i in pl.items}
        ordered = sorted(added, key=lambda po: (self.qname(po[0], use=False), str(po[1])))
        for predicate, obj in ordered:
            same = next(
                (
                    i
                    for pl in plists
                    for i in pl.items
                    if i.verb == predicate and any(id(o) not in gone for o in i.objects)
                ),
                None,
            )
            if same is not None:
                at_item.setdefault(id(same), []).append(self.obj_text(obj))
            else:
                at_plist.append(f"{self.verb_text(predicate)} {self.obj_text(obj)}")
        for key, texts in at_item.items():
            item = items[key]
            kept = [o for o in item.objects if id(o) not in gone]
            sep = self.separator(kept[-1].start, ",")
            self.edits.append(TextEdit(kept[-1].end, kept[-1].end, "".join(sep + t for t in texts)))
        if at_plist:
            plist = plists[0]
            kept_items = [i for i in plist.items if any(id(o) not in gone for o in i.objects)]
            if not kept_items:
                raise Unsure("no triple left to add a triple after")
            last = kept_items[-1]
            sep = self.separator(last.start, ";")
            text = "".join(sep + t for t in at_plist)
            self.edits.append(TextEdit(last.end, last.end, text, order=1))

    def separator(self, start: int, mark: str) -> str:
        """``" ;"`` and a new line with the indent of the line at ``start``, if it begins it."""
        line_start = self.text.rfind("\n", 0, start) + 1
        lead = self.text[line_start:start]
        if not lead.strip():
            return f" {mark}\n{lead}"
        return f" {mark} "

    def remove_subject(self, subject: URIRef, gone: set[tuple[Node, Node]]) -> None:
        statements = self.of.get(subject, [])
        located = {(p, o) for (s, p, o) in self.at if s == subject}
        if not statements or gone - located:
            raise Unsure(f"{subject} has triples outside its statements")
        text = self.text
        for statement in statements:
            start = text.rfind("\n", 0, statement.start) + 1
            end = text.find("\n", statement.end)
            end = len(text) if end < 0 else end + 1
            rest = text[statement.end : end].strip()
            if text[start : statement.start].strip() or (rest and not rest.startswith("#")):
                raise Unsure(f"{subject}'s statement shares its lines")
            # A blank line on both sides: one of them goes too.
            before_blank = (
                start == 0 or not text[text.rfind("\n", 0, start - 1) + 1 : start].strip()
            )
            next_end = text.find("\n", end)
            next_end = len(text) if next_end < 0 else next_end + 1
            if before_blank and end < len(text) and not text[end:next_end].strip():
                end = next_end
            elif before_blank and end == len(text) and start > 0:
                start = text.rfind("\n", 0, start - 1) + 1  # the file ends as it did
            self.edits.append(TextEdit(start, end, ""))

    # new statements

    def add_subjects(self, subjects: list[URIRef]) -> None:
        places: dict[int, list[str]] = {}
        compact_at: dict[int, bool] = {}
        for subject in subjects:
            anchor = self.anchor(subject)
            order = [i.verb for i in anchor.plist.items] if anchor else []
            one_line = anchor is not None and "\n" not in self.text[anchor.start : anchor.end]
            # As many predicates on the subject's line as the statement it follows has there.
            first_line = 1
            if anchor is not None:
                line_end = self.text.find("\n", anchor.start)
                first_line = sum(
                    1 for i in anchor.plist.items if i.start < line_end or line_end < 0
                )
            block = self.statement_text(subject, order, one_line, max(first_line, 1))
            if anchor is None:
                position, compact = len(self.text), False
            else:
                end = self.text.find("\n", anchor.end)
                position = len(self.text) if end < 0 else end + 1
                # Statements one to a line with no blank line between: the new one too.
                start = self.text.rfind("\n", 0, anchor.start)
                previous = self.text[self.text.rfind("\n", 0, max(start, 0)) + 1 : max(start, 0)]
                next_end = self.text.find("\n", position)
                next_line = self.text[position : None if next_end < 0 else next_end]
                neighbour = bool(next_line.strip()) or (
                    bool(previous.strip()) and not previous.lstrip().startswith("#")
                )
                compact = one_line and neighbour
            places.setdefault(position, []).append(block)
            compact_at[position] = compact
        for position, blocks in places.items():
            if compact_at[position]:
                text = "".join(b + "\n" for b in blocks)
            else:
                text = "".join("\n" + b + "\n" for b in blocks)
                if position == len(self.text) and not self.text.endswith("\n"):
                    text = "\n" + text
            self.edits.append(TextEdit(position, position, text, order=2))

    def anchor(self, subject: URIRef) -> Statement | None:
        """The last statement of the same class with the most IRIs in common, if any."""
        types = set(self.after.objects(subject, RDF.type))
        links = {
            (p, o)
            for p, o in self.after.predicate_objects(subject)
            if isinstance(o, URIRef) and p != RDF.type
        }
        best: tuple[int, int] | None = None
        found = None
        for index, statement in enumerate(self.statements):
            other = statement.subject.term
            if not isinstance(other, URIRef) or (other, None, None) not in self.after:
                continue
            if not types & set(self.before.objects(other, RDF.type)):
                continue
            score = (len(links & set(self.before.predicate_objects(other))), index)
            if best is None or score > best:
                best, found = score, statement
        return found

    def statement_text(
        self, subject: URIRef, order: list[URIRef], one_line: bool, first_line: int
    ) -> str:
        rank: dict[Node, int] = {p: i for i, p in reversed(list(enumerate(order)))}
        predicates = sorted(
            set(self.after.predicates(subject)),
            key=lambda p: (p != RDF.type, rank.get(p, len(rank)), self.qname(p, use=False)),
        )
        parts = []
        for predicate in predicates:
            objects = list(self.after.objects(subject, predicate))
            texts = sorted(self.obj_text(o) for o in objects)
            verb = self.verb_text(predicate)
            listed = " , ".join(texts)
            if len(texts) > 1 and (any(isinstance(o, BNode) for o in objects) or len(listed) > 60):
                parts.append(verb + "\n        " + " ,\n        ".join(texts))
            else:
                parts.append(f"{verb} {listed}")
        head = self.qname(subject)
        if one_line:
            line = f"{head} {' ; '.join(parts)} ."
            if len(line) <= LINE_WIDTH and "\n" not in line:
                return line
        lines = [" ; ".join(parts[:first_line]), *parts[first_line:]]
        return head + " " + " ;\n    ".join(lines) + " ."

    # terms as text

    def obj_text(self, node: Node, depth: int = 0) -> str:
        if isinstance(node, Literal):
            return self.literal_text(node)
        if node == RDF.nil:
            return "( )"
        if isinstance(node, URIRef):
            return self.qname(node)
        if not isinstance(node, BNode) or depth > 64:
            raise Unsure(f"cannot write {node!r}")
        if node in self.before_nodes or len(set(self.after.subject_predicates(node))) != 1:
            raise Unsure("a blank node that is not new or is referred to twice")
        items = self.list_items(node)
        if items is not None:
            inner = " ".join(self.obj_text(i, depth + 1) for i in items)
            return f"( {inner} )"
        parts = []
        predicates = sorted(
            set(self.after.predicates(node)),
            key=lambda p: (p != RDF.type, self.qname(p, use=False)),
        )
        for predicate in predicates:
            texts = sorted(self.obj_text(o, depth + 1) for o in self.after.objects(node, predicate))
            parts.append(f"{self.verb_text(predicate)} {' , '.join(texts)}")
        return f"[ {' ; '.join(parts)} ]" if parts else "[ ]"

    def list_items(self, node: Node) -> list[Node] | None:
        items: list[Node] = []
        while node != RDF.nil:
            if set(self.after.predicates(node)) != {RDF.first, RDF.rest}:
                return None
            firsts, rests = (
                list(self.after.objects(node, RDF.first)),
                list(self.after.objects(node, RDF.rest)),
            )
            if len(firsts) != 1 or len(rests) != 1 or len(items) > 10_000:
                return None
            items.append(firsts[0])
            node = rests[0]
            if node != RDF.nil and len(set(self.after.subject_predicates(node))) != 1:
                return None
        return items

    def literal_text(self, literal: Literal) -> str:
        lexical, datatype = str(literal), literal.datatype
        bare = {XSD.integer: INTEGER, XSD.decimal: DECIMAL, XSD.double: DOUBLE}
        if datatype in bare and bare[datatype].fullmatch(lexical):
            return lexical
        if datatype == XSD.boolean and lexical in ("true", "false"):
            return lexical
        quoted = '"' + "".join(_QUOTE.get(c, c) for c in lexical) + '"'
        if literal.language:
            return f"{quoted}@{literal.language}"
        if datatype is not None:
            return f"{quoted}^^{self.qname(datatype)}"
        return quoted

    def verb_text(self, predicate: Node) -> str:
        return "a" if predicate == RDF.type else self.qname(predicate)

    def qname(self, iri: Node, *, use: bool = True) -> str:
        """``prefix:local`` with the file's prefixes (else a known one, added to the file if
        ``use``), else ``<iri>``."""
        text = str(iri)
        for table, new in ((self.prefixes, False), (self.known, True)):
            fits = sorted(
                (
                    (len(ns), prefix)
                    for prefix, ns in table.items()
                    if text.startswith(ns) and LOCAL.fullmatch(text[len(ns) :])
                ),
                key=lambda f: (-f[0], f[1]),
            )
            if fits:
                prefix = fits[0][1]
                if new and use:
                    if self.reader.directives_end < 0:
                        break  # a file without prefixes gets none: the IRI in full
                    self.new_prefixes[prefix] = table[prefix]
                return f"{prefix}:{text[len(table[prefix]) :]}"
        if any(c in text for c in '<>"{}|^`\\ '):
            raise Unsure(f"an IRI that cannot be written: {text!r}")
        return f"<{text}>"

    def add_prefixes(self) -> None:
        at = self.reader.directives_end
        lines = "".join(f"\n@prefix {p}: <{ns}> ." for p, ns in sorted(self.new_prefixes.items()))
        self.edits.append(TextEdit(at, at, lines))

    # applying the edits

    def apply(self) -> str:
        edits = sorted(self.edits, key=lambda e: (e.start, e.end, e.order))
        out, at = [], 0
        for edit in edits:
            if edit.start < at:
                raise Unsure("two changes of the same text")
            out.append(self.text[at : edit.start])
            out.append(edit.text)
            at = edit.end
        out.append(self.text[at:])
        return "".join(out)


_QUOTE = {"\\": "\\\\", '"': '\\"', "\n": "\\n", "\r": "\\r", "\t": "\\t"}
