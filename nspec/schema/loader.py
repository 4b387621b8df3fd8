"""Load a YAML spec into plain data with source positions, under hard limits.

The text is parsed into PyYAML events (libyaml's parser when available) and a
small composer of our own turns them straight into plain dict/list/str/int/
float/bool/None, recording a :class:`Pos` for every value. Doing the composing
here rather than with ``yaml.compose`` means every limit acts while the
document streams in (a composed node graph of an 8 MB file can take seconds
and a gigabyte before any count could be checked), aliases are expanded
explicitly and counted (an alias bomb stops after ``max_alias_nodes``), their
use site gets its own position, and explicit tags are seen as written. No
Python object is ever constructed from a tag.
"""

from __future__ import annotations

import copy
import os
import stat
from dataclasses import dataclass

import yaml
from yaml import events as ev
from yaml.constructor import SafeConstructor
from yaml.nodes import ScalarNode
from yaml.resolver import Resolver

from nspec.diagnostics import Collector, NSpecError, SourceLoc

_LIBYAML = bool(getattr(yaml, "__with_libyaml__", False))
_LOADER = yaml.CSafeLoader if _LIBYAML else yaml.SafeLoader
_T = "tag:yaml.org,2002:"
_ALLOWED = {_T + t for t in ("str", "int", "float", "bool", "null", "seq", "map")}
_RESOLVER = Resolver()
_SAFE = SafeConstructor()
_CONVERT = {  # tag -> PyYAML's own safe scalar rules (YAML 1.1: 1e-4, .inf, 0x10, yes, ~)
    _T + "null": lambda node: None,
    _T + "bool": _SAFE.construct_yaml_bool,
    _T + "int": _SAFE.construct_yaml_int,
    _T + "float": _SAFE.construct_yaml_float,
}


@dataclass(frozen=True)
class Limits:
    max_bytes: int = 8 * 1024 * 1024  # file size, in UTF-8 bytes
    max_nodes: int = 2_000_000  # values produced, alias expansions included (keys not counted)
    max_alias_nodes: int = 10_000  # values produced by expanding aliases
    max_depth: int = 64  # the top-level mapping is depth 1, its values depth 2, ...


@dataclass(frozen=True, slots=True)
class Pos:
    key: SourceLoc | None  # where the mapping key starts (None for list items and the root)
    value: SourceLoc  # where the value starts and (end_line/end_col) ends
    quoted: bool  # single- or double-quoted scalar: col points at the quote


@dataclass
class Loaded:
    file: str
    text: str
    data: dict
    positions: dict[tuple, Pos]

    def loc(self, path: tuple, key: bool = False) -> SourceLoc:
        """Where ``path`` is; for an unknown path, the nearest known ancestor."""
        path = tuple(path)
        pos = self.positions.get(path)
        if pos is not None:
            return pos.key if key and pos.key is not None else pos.value
        for i in range(len(path) - 1, -1, -1):
            pos = self.positions.get(path[:i])
            if pos is not None:
                return pos.key or pos.value
        return SourceLoc(self.file, 1, 1)


def _short(tag: str) -> str:
    return "!!" + tag[len(_T):] if tag.startswith(_T) else tag


class _Frame:
    __slots__ = ("data", "path", "seq", "anchor", "start", "mark", "own_key", "key", "key_loc")

    def __init__(self, data, path, seq, anchor, start, mark, own_key):
        self.data, self.path, self.seq, self.anchor = data, path, seq, anchor
        self.start, self.mark, self.own_key = start, mark, own_key  # own_key: where this value's key is
        self.key = self.key_loc = None  # the pending key of a mapping, awaiting its value


class _Composer:
    def __init__(self, file: str, text: str, limits: Limits):
        self.file, self.text, self.limits = file, text, limits
        self.diags = Collector()
        self.positions: dict[tuple, Pos] = {}
        self.order: list[tuple] = []  # paths in document order: a subtree is a contiguous run
        self.anchors: dict[str, tuple] = {}  # name -> (value, path, first, end) into order
        self.stack: list[_Frame] = []
        self.root: dict | None = None
        self.nodes = self.alias_nodes = 0

    def loc(self, start, end=None) -> SourceLoc:
        if end is None:
            return SourceLoc(self.file, start.line + 1, start.column + 1)
        return SourceLoc(self.file, start.line + 1, start.column + 1, end.line + 1, end.column + 1)

    def fail(self, code: str, message: str, loc: SourceLoc | None, notes=()):
        self.diags.add(code, message, loc, notes=notes)
        raise NSpecError(self.diags.diagnostics, {self.file: self.text}) from None

    def run(self) -> dict:
        documents = 0
        for e in yaml.parse(self.text, Loader=_LOADER):
            kind = type(e)
            if kind is ev.ScalarEvent:
                self.scalar(e)
            elif kind is ev.MappingStartEvent or kind is ev.SequenceStartEvent:
                self.start(e, kind is ev.SequenceStartEvent)
            elif kind is ev.MappingEndEvent or kind is ev.SequenceEndEvent:
                self.end(e)
            elif kind is ev.AliasEvent:
                self.alias(e)
            elif kind is ev.DocumentStartEvent:
                documents += 1
                if documents > 1:
                    self.fail("NS108", "the file holds several YAML documents; a spec is one mapping",
                              self.loc(e.start_mark), ["remove the '---' separators or split the file"])
        if self.root is None:
            self.fail("NS108", "the file is empty; a spec is a mapping of keys", SourceLoc(self.file, 1, 1))
        if self.diags.has_errors:
            raise NSpecError(self.diags.diagnostics, {self.file: self.text})
        return self.root

    # -- placing values ------------------------------------------------------------------

    def slot(self, e):
        """(frame, path, key_loc) for a value event, or None when ``e`` was a mapping key."""
        if not self.stack:
            if type(e) is not ev.MappingStartEvent:
                what = {ev.SequenceStartEvent: "a list", ev.AliasEvent: "an alias"}.get(type(e), "a scalar")
                if type(e) is ev.ScalarEvent and e.value == "" and e.tag is None:
                    what = "empty"
                self.fail("NS108", f"the document is {what}; a spec must be a mapping of keys",
                          self.loc(e.start_mark))
            return None, (), None
        f = self.stack[-1]
        if f.seq:
            return f, f.path + (len(f.data),), None
        if f.key is None:
            self.key(f, e)
            return None
        path, key_loc = f.path + (f.key,), f.key_loc
        f.key = None
        return f, path, key_loc

    def key(self, f: _Frame, e) -> None:
        if type(e) is not ev.ScalarEvent:
            what = "an alias" if type(e) is ev.AliasEvent else "a list or mapping"
            self.fail("NS109", f"mapping keys must be plain scalars, not {what}", self.loc(e.start_mark))
        loc = self.loc(e.start_mark, e.end_mark)
        tag = self.tag(e, loc)
        if tag == _T + "merge":
            self.diags.add("NS109", "merge keys ('<<') are not supported; write the keys out", loc)
        if e.anchor:
            self.diags.add("NS109", f"anchors on mapping keys (&{e.anchor}) are not supported", loc)
        if e.value in f.data:
            first = self.positions[f.path + (e.value,)].key
            self.diags.add("NS103", f"duplicate key '{e.value}'", loc,
                           notes=[f"first defined at line {first.line}, column {first.col}"])
        f.key, f.key_loc = e.value, loc

    def record(self, path: tuple, pos: Pos, mark) -> None:
        lim = self.limits
        self.nodes += 1
        if self.nodes > lim.max_nodes:
            self.fail("NS107", f"the document has more than {lim.max_nodes} YAML nodes", self.loc(mark))
        if len(path) >= lim.max_depth:
            self.fail("NS106", f"values are nested more than {lim.max_depth} levels deep", self.loc(mark))
        self.positions[path] = pos
        self.order.append(path)

    @staticmethod
    def put(f: _Frame | None, path: tuple, value) -> None:
        if f is not None:
            if f.seq:
                f.data.append(value)
            else:
                f.data[path[-1]] = value

    # -- events ----------------------------------------------------------------------------

    def tag(self, e, loc: SourceLoc) -> str:
        if e.tag is None or e.tag == "!":
            return _RESOLVER.resolve(ScalarNode, e.value, e.implicit)
        if e.tag not in _ALLOWED:
            self.diags.add("NS109", f"unsupported YAML tag {_short(e.tag)}", loc,
                           notes=["only the standard !!str !!int !!float !!bool !!null tags are allowed"])
        return e.tag

    def scalar(self, e) -> None:
        slot = self.slot(e)
        if slot is None:
            return
        f, path, key_loc = slot
        loc = self.loc(e.start_mark, e.end_mark)
        tag = self.tag(e, loc)
        value = e.value  # str, and timestamps or other implicit types kept as their source text
        if tag in _CONVERT:
            try:
                value = _CONVERT[tag](ScalarNode(tag, e.value))
            except Exception:
                self.diags.add("NS109", f"'{e.value}' is not a valid {_short(tag)}", loc)
        self.record(path, Pos(key_loc, loc, e.style in ("'", '"')), e.start_mark)
        self.put(f, path, value)
        if e.anchor:
            self.anchor(e, value, path)

    def start(self, e, seq: bool) -> None:
        f, path, key_loc = self.slot(e)
        expected = _T + ("seq" if seq else "map")
        if e.tag not in (None, "!", expected):
            self.diags.add("NS109", f"unsupported YAML tag {_short(e.tag)}", self.loc(e.start_mark))
        data: list | dict = [] if seq else {}
        self.record(path, Pos(key_loc, self.loc(e.start_mark, e.end_mark), False), e.start_mark)
        self.put(f, path, data)
        if f is None:
            self.root = data
        self.stack.append(_Frame(data, path, seq, e.anchor, len(self.order) - 1, e.start_mark, key_loc))

    def end(self, e) -> None:
        f = self.stack.pop()
        self.positions[f.path] = Pos(f.own_key, self.loc(f.mark, e.end_mark), False)
        if f.anchor:
            self.anchor(f, f.data, f.path, first=f.start)

    def anchor(self, e, value, path: tuple, first: int | None = None) -> None:
        name = e.anchor
        if name in self.anchors:
            where = self.positions[self.anchors[name][1]].value
            self.fail("NS102", f"anchor &{name} is defined twice", self.positions[path].value,
                      [f"first defined at line {where.line}, column {where.col}"])
        end = len(self.order)
        self.anchors[name] = (value, path, end - 1 if first is None else first, end)

    def alias(self, e) -> None:
        slot = self.slot(e)
        if slot is None:
            return
        f, path, key_loc = slot
        here = self.loc(e.start_mark, e.end_mark)
        if e.anchor not in self.anchors:
            if any(fr.anchor == e.anchor for fr in self.stack):
                self.fail("NS109", f"alias *{e.anchor} refers to a value that contains it", here)
            self.fail("NS102", f"alias *{e.anchor} refers to no anchor defined before it", here)
        value, anchor_path, first, end = self.anchors[e.anchor]
        lim = self.limits
        self.alias_nodes += end - first
        if self.alias_nodes > lim.max_alias_nodes:
            self.fail("NS104", f"aliases expand to more than {lim.max_alias_nodes} YAML nodes", here,
                      ["nested aliases multiply (a 'billion laughs' document); write the values out"])
        cut = len(anchor_path)
        for i in range(first, end):
            old = self.order[i]
            pos = Pos(key_loc, here, False) if i == first else self.positions[old]
            self.record(path + old[cut:], pos, e.start_mark)
        self.put(f, path, copy.deepcopy(value) if isinstance(value, (list, dict)) else value)


# --------------------------------------------------------------------------- public API


def _too_large(file: str, size: int, limits: Limits) -> NSpecError:
    c = Collector()
    c.add("NS105", f"the file is {size} bytes; the limit is {limits.max_bytes}", SourceLoc(file, 1, 1))
    return NSpecError(c.diagnostics, {file: ""})


def _offset_loc(file: str, text: str, index: int) -> SourceLoc:
    line_start = text.rfind("\n", 0, index) + 1
    return SourceLoc(file, text.count("\n", 0, index) + 1, index - line_start + 1)


def load_text(text: str | bytes, file: str = "<string>", limits: Limits = Limits()) -> Loaded:
    """Parse a spec held in memory; raises :class:`NSpecError`."""
    c = Collector()
    if isinstance(text, (bytes, bytearray)):
        if len(text) > limits.max_bytes:
            raise _too_large(file, len(text), limits)
        try:
            text = bytes(text).decode("utf-8")
        except UnicodeDecodeError as e:
            raw = bytes(text)
            shown = raw.decode("utf-8", "replace")
            start = raw.rfind(b"\n", 0, e.start) + 1
            col = len(raw[start:e.start].decode("utf-8", "replace")) + 1
            loc = SourceLoc(file, raw.count(b"\n", 0, e.start) + 1, col)
            c.add("NS101", f"the file is not valid UTF-8 (byte 0x{raw[e.start]:02x})", loc,
                  notes=["save the file as UTF-8"])
            raise NSpecError(c.diagnostics, {file: shown}) from None
    elif len(text) > limits.max_bytes or (
        len(text) * 4 > limits.max_bytes and len(text.encode("utf-8", "surrogatepass")) > limits.max_bytes
    ):
        raise _too_large(file, len(text.encode("utf-8", "surrogatepass")), limits)
    if text.startswith("\ufeff"):
        text = text[1:]
    composer = _Composer(file, text, limits)
    try:
        data = composer.run()
    except RecursionError:
        composer.fail("NS106", f"values are nested more than {limits.max_depth} levels deep", None)
    except UnicodeEncodeError as e:
        composer.fail("NS101", "the text holds a character that is not valid UTF-8",
                      _offset_loc(file, text, e.start))
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        loc = composer.loc(mark) if mark else None
        problem = e.problem or e.context or "invalid YAML"
        if "maximum nesting depth" in problem:  # libyaml's own limit (1000), met while scanning ahead
            composer.fail("NS106", f"values are nested more than {limits.max_depth} levels deep", loc,
                          ["the YAML parser stopped at its own nesting limit"])
        notes = []
        if e.context and e.problem:
            cm = e.context_mark
            notes.append(e.context + (f" at line {cm.line + 1}, column {cm.column + 1}" if cm else ""))
        composer.fail("NS102", problem, loc, notes)
    except yaml.reader.ReaderError as e:
        index = e.position
        if _LIBYAML:  # libyaml reports a UTF-8 byte offset
            index = len(text.encode("utf-8")[:index].decode("utf-8", "ignore"))
        composer.fail("NS102", f"{e.reason} (character {e.character!r})", _offset_loc(file, text, index))
    except yaml.YAMLError as e:
        composer.fail("NS102", str(e), None)
    return Loaded(file, text, data, composer.positions)


def load_file(path: str | os.PathLike, limits: Limits = Limits()) -> Loaded:
    """Read and parse a spec file; raises :class:`NSpecError`. Checks the size before reading."""
    file = os.fsdecode(path)
    try:
        st = os.stat(file)
        if stat.S_ISDIR(st.st_mode):
            raise IsADirectoryError(21, "is a directory")
        if st.st_size > limits.max_bytes:
            raise _too_large(file, st.st_size, limits)
        with open(file, "rb") as fh:
            data = fh.read(limits.max_bytes + 1)  # a pipe or a growing file may lie in stat
    except OSError as e:
        c = Collector()
        c.add("NS100", f"cannot read '{file}': {e.strerror or e}", None)
        raise NSpecError(c.diagnostics, {}) from None
    if len(data) > limits.max_bytes:
        raise _too_large(file, len(data), limits)
    return load_text(data, file, limits)
