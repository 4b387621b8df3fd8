"""Load a YAML spec into plain data with source positions, under hard limits.

PyYAML's safe parser (libyaml's when built) turns the text into events, and a
small composer here turns those straight into plain dict/list/str/int/float/
bool/None, recording a :class:`Pos` for every value. Composing here rather
than with ``yaml.compose`` lets every limit act while the document streams in
(composing the node graph of an 8 MB flat list first takes ~20 s and 1 GB),
expands and counts aliases explicitly (an alias bomb stops after
``max_alias_nodes``), gives each alias use its own position, and sees explicit
tags as written. No Python object is ever constructed from a tag.
"""

from __future__ import annotations

import re

import copy
import dataclasses
import gc
import os
from dataclasses import dataclass
from pathlib import Path

import yaml
from yaml import events as ev
from yaml.constructor import SafeConstructor
from yaml.nodes import ScalarNode
from yaml.resolver import Resolver

from nspec import files
from nspec.diagnostics import Collector, NSpecError, SourceLoc

_LIBYAML = bool(getattr(yaml, "__with_libyaml__", False))
_LOADER = yaml.CSafeLoader if _LIBYAML else yaml.SafeLoader
_T = "tag:yaml.org,2002:"
_ALLOWED = {_T + t for t in ("str", "int", "float", "bool", "null", "seq", "map")}
_FLOAT_12 = re.compile(r"^[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?$")
# Implicit YAML 1.1 types that a spec never means; see _Composer.plain_value.
_ODD_FORMS = {"timestamp": "a YAML timestamp", "value": "a YAML value key ('=')", "merge": "a YAML merge key"}
_ODD_NUMBER = re.compile(r"^[-+]?(0b[01_]+|0[0-7_]+|[0-9][0-9_]*(:[0-5]?[0-9])+(\.[0-9_]*)?)$")
_RESOLVER, _SAFE, _NOTHING = Resolver(), SafeConstructor(), object()
_CONVERT = {  # PyYAML's own safe scalar rules, so YAML 1.1 forms come out as safe_load gives them
    _T + "null": lambda node: None,
    _T + "bool": _SAFE.construct_yaml_bool,
    _T + "int": _SAFE.construct_yaml_int,
    _T + "float": _SAFE.construct_yaml_float,
}


@dataclass(frozen=True)
class Limits:
    max_bytes: int = 8 * 1024 * 1024  # file size in UTF-8 bytes
    max_nodes: int = 500_000  # values produced, alias expansions included (keys are not counted)
    max_alias_nodes: int = 10_000  # values produced by expanding aliases
    max_depth: int = 64  # the top-level mapping is depth 1, its values depth 2, ...


@dataclass(frozen=True, slots=True)
class Pos:
    key: SourceLoc | None  # where the mapping key starts (None for list items and the root)
    value: SourceLoc  # where the value starts, with end_line/end_col where it ends
    quoted: bool  # a single- or double-quoted scalar: value.col is the opening quote


@dataclass
class Loaded:
    file: str
    text: str
    data: dict
    positions: dict[tuple, Pos]
    root: str | None = None  # the project root of the files it names; None: found from the file's folder

    def loc(self, path: tuple, key: bool = False) -> SourceLoc:
        """Where ``path`` is (its key with ``key=True``); else its nearest known ancestor's key."""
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
    """An open list or mapping."""

    __slots__ = ("data", "path", "anchor", "first", "mark", "own_key", "key", "key_loc")

    def __init__(self, data, path, anchor, first, mark, own_key):
        self.data, self.path, self.anchor, self.first = data, path, anchor, first
        self.mark, self.own_key = mark, own_key  # where it starts; where its own key is
        self.key = self.key_loc = None  # a mapping's key that awaits its value


class _Composer:
    """Builds plain data and positions from PyYAML events, enforcing the limits."""

    def __init__(self, file: str, text: str, limits: Limits):
        self.file, self.text, self.limits = file, text, limits
        self.diags = Collector()  # problems that do not stop the load; reported together at the end
        self.positions: dict[tuple, Pos | None] = {}
        self.order: list[tuple] = []  # paths in document order: any subtree is a contiguous run
        self.anchors: dict[str, tuple] = {}  # name -> (value, path, first, end) as indexes into order
        self.stack: list[_Frame] = []
        self.root: dict | None = None
        self.nodes = self.alias_nodes = 0
        self.plain: dict[str, object] = {}  # plain scalar text -> value (specs repeat a lot)

    def loc(self, m, n=None) -> SourceLoc:
        if n is None:
            return SourceLoc(self.file, m.line + 1, m.column + 1)
        return SourceLoc(self.file, m.line + 1, m.column + 1, n.line + 1, n.column + 1)

    def fail(self, code: str, message: str, loc: SourceLoc | None, notes=()):
        self.diags.add(code, message, loc, notes=notes)
        raise NSpecError(self.diags.diagnostics, {self.file: self.text}) from None

    def run(self) -> dict:
        parser, documents = _LOADER(self.text), 0
        try:
            while True:
                e = parser.get_event()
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
                elif kind is ev.StreamEndEvent or e is None:
                    break
        finally:
            parser.dispose()
        if self.root is None:
            self.fail("NS108", "the file is empty; a spec is a mapping of keys", SourceLoc(self.file, 1, 1))
        if self.diags.has_errors:
            raise NSpecError(self.diags.diagnostics, {self.file: self.text})
        return self.root

    def slot(self, e):
        """(parent frame, path, key loc) for a value event, or None when ``e`` was a mapping key."""
        if not self.stack:
            if type(e) is not ev.MappingStartEvent:
                what = {ev.SequenceStartEvent: "a list", ev.AliasEvent: "an alias"}.get(type(e), "a scalar")
                if type(e) is ev.ScalarEvent and e.value == "" and e.tag is None:
                    what = "empty"
                self.fail("NS108", f"the document is {what}; a spec must be a mapping of keys",
                          self.loc(e.start_mark))
            return None, (), None
        f = self.stack[-1]
        if f.key_loc is not None:  # a mapping with a key waiting: this is its value
            slot = f, f.path + (f.key,), f.key_loc
            f.key_loc = None
            return slot
        if type(f.data) is list:
            return f, f.path + (len(f.data),), None
        if type(e) is not ev.ScalarEvent:
            what = "an alias" if type(e) is ev.AliasEvent else "a list or mapping"
            self.fail("NS109", f"mapping keys must be plain scalars, not {what}", self.loc(e.start_mark))
        loc = self.loc(e.start_mark, e.end_mark)
        if e.tag is not None and e.tag != "!":
            self.check_tag(e.tag, loc)
        elif e.value == "<<" and e.implicit[0]:
            self.diags.add("NS109", "merge keys ('<<') are not supported; write the keys out", loc)
        if e.anchor:
            self.diags.add("NS109", f"anchors on mapping keys (&{e.anchor}) are not supported", loc)
        if e.value in f.data:
            first = self.positions[f.path + (e.value,)].key
            self.diags.add("NS103", f"duplicate key '{e.value}'", loc,
                           notes=[f"the first one is at line {first.line}, column {first.col}"])
        f.key, f.key_loc = e.value, loc
        return None

    def record(self, f: _Frame | None, path: tuple, value, pos: Pos | None, loc: SourceLoc) -> None:
        lim = self.limits
        self.nodes += 1
        if self.nodes > lim.max_nodes:
            self.fail("NS107", f"the document has more than {lim.max_nodes} YAML nodes", loc)
        if len(path) >= lim.max_depth:
            self.fail("NS106", f"values are nested more than {lim.max_depth} levels deep", loc)
        self.positions[path] = pos
        self.order.append(path)
        if f is not None:
            if type(f.data) is list:
                f.data.append(value)
            else:
                f.data[path[-1]] = value

    def check_tag(self, tag: str, loc: SourceLoc) -> None:
        if tag not in _ALLOWED:
            self.diags.add("NS109", f"unsupported YAML tag {_short(tag)}", loc,
                           notes=["only the standard !!str !!int !!float !!bool !!null tags are allowed"])

    def scalar(self, e) -> None:
        slot = self.slot(e)
        if slot is None:
            return
        f, path, key_loc = slot
        m, n = e.start_mark, e.end_mark
        loc = SourceLoc(self.file, m.line + 1, m.column + 1, n.line + 1, n.column + 1)
        value = e.value  # str; timestamps and other implicit types stay their source text
        if e.tag is None or e.tag == "!":
            if e.implicit[0]:  # plain: resolved by PyYAML's (YAML 1.1) rules
                value = self.plain.get(e.value, _NOTHING)
                if value is _NOTHING:
                    reported = len(self.diags.diagnostics)
                    value = self.plain_value(e.value, e.implicit, loc)
                    if len(self.diags.diagnostics) == reported:  # an error is reported at each place
                        self.plain[e.value] = value
        else:
            self.check_tag(e.tag, loc)
            if e.tag in _CONVERT:
                try:
                    value = _CONVERT[e.tag](ScalarNode(e.tag, e.value))
                except Exception:
                    self.diags.add("NS109", f"'{e.value}' is not a valid {_short(e.tag)}", loc)
        self.record(f, path, value, Pos(key_loc, loc, e.style in ("'", '"')), loc)
        if e.anchor:
            self.anchor(e.anchor, value, path, len(self.order) - 1)

    def plain_value(self, text: str, implicit, loc: SourceLoc):
        """A plain scalar's value by PyYAML's YAML 1.1 rules, less the forms a spec does not take.

        Timestamps, ``=``, ``<<``, sexagesimal (``1:30``), binary (``0b101``) and
        leading-zero octal (``017``) numbers are NS109 errors: read as a string or a
        number they silently mean something else (``2001-12-14`` would be
        arithmetic). Integers too long to convert are NS218.
        """
        tag = _RESOLVER.resolve(ScalarNode, text, implicit)
        odd = _ODD_FORMS.get(tag[len(_T):]) if tag.startswith(_T) else None
        if odd is None and tag in (_T + "int", _T + "float") and _ODD_NUMBER.match(text):
            odd = "a YAML 1.1 sexagesimal, binary or octal number"
        if odd is not None:
            self.diags.add("NS109", f"'{text[:40]}' is {odd}", loc,
                           notes=[f"quote it (\"{text[:40]}\") to give a string, or write a plain decimal number"])
            return text
        if tag not in _CONVERT:
            return float(text) if _FLOAT_12.match(text) else text  # YAML 1.2 floats such as 1e-4
        try:
            value = _CONVERT[tag](ScalarNode(tag, text))
        except ValueError:  # Python's limit on the digits of an int
            self.diags.add("NS218", f"a number of {len(text)} digits is not finite", loc,
                           notes=["numbers in a spec must be finite, with magnitude below 1.8e308"])
            return None
        return value

    def start(self, e, seq: bool) -> None:
        f, path, key_loc = self.slot(e)
        loc = self.loc(e.start_mark)
        if e.tag not in (None, "!", _T + ("seq" if seq else "map")):
            self.diags.add("NS109", f"unsupported YAML tag {_short(e.tag)}", loc)
        data: list | dict = [] if seq else {}
        self.record(f, path, data, None, loc)  # its Pos is set when it ends
        if f is None:
            self.root = data
        self.stack.append(_Frame(data, path, e.anchor, len(self.order) - 1, e.start_mark, key_loc))

    def end(self, e) -> None:
        f = self.stack.pop()
        self.positions[f.path] = Pos(f.own_key, self.loc(f.mark, e.end_mark), False)
        if f.anchor:
            self.anchor(f.anchor, f.data, f.path, f.first)

    def anchor(self, name: str, value, path: tuple, first: int) -> None:
        if name in self.anchors:
            where = self.positions[self.anchors[name][1]].value
            self.fail("NS102", f"anchor &{name} is defined twice", self.positions[path].value,
                      [f"the first one is at line {where.line}, column {where.col}"])
        self.anchors[name] = (value, path, first, len(self.order))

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
        self.alias_nodes += end - first
        if self.alias_nodes > self.limits.max_alias_nodes:
            self.fail("NS104", f"aliases expand to more than {self.limits.max_alias_nodes} YAML nodes", here,
                      ["nested aliases multiply (a 'billion laughs' document); write the values out"])
        value = copy.deepcopy(value) if isinstance(value, (list, dict)) else value
        self.record(f, path, value, Pos(key_loc, here, False), here)
        cut = len(anchor_path)
        for old in self.order[first + 1:end]:  # the copied subtree keeps the anchor's positions
            self.record(None, path + old[cut:], None, self.positions[old], here)


def _fail(code: str, message: str, loc: SourceLoc | None, sources: dict, notes=()) -> NSpecError:
    c = Collector()
    c.add(code, message, loc, notes=notes)
    return NSpecError(c.diagnostics, sources)


def _too_large(file: str, size: int, limits: Limits) -> NSpecError:
    return _fail("NS105", f"the file is {size} bytes; the limit is {limits.max_bytes}",
                 SourceLoc(file, 1, 1), {file: ""})


def _index_loc(file: str, text: str, index: int) -> SourceLoc:
    return SourceLoc(file, text.count("\n", 0, index) + 1, index - text.rfind("\n", 0, index))


def load_text(text: str | bytes, file: str = "<string>", limits: Limits = Limits()) -> Loaded:
    """Parse a spec held in memory (bytes are decoded as UTF-8); raises :class:`NSpecError`."""
    if isinstance(text, (bytes, bytearray)):
        raw = bytes(text)
        if len(raw) > limits.max_bytes:
            raise _too_large(file, len(raw), limits)
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as e:
            line_start = raw.rfind(b"\n", 0, e.start) + 1
            loc = SourceLoc(file, raw.count(b"\n", 0, e.start) + 1,
                            len(raw[line_start:e.start].decode("utf-8", "replace")) + 1)
            raise _fail("NS101", f"the file is not valid UTF-8 (byte 0x{raw[e.start]:02x})", loc,
                        {file: raw.decode("utf-8", "replace")}, ["save it as UTF-8"]) from None
    else:
        size = len(text)
        if size <= limits.max_bytes < size * 4:  # only then can the UTF-8 width of characters matter
            size = len(text.encode("utf-8", "surrogatepass"))
        if size > limits.max_bytes:
            raise _too_large(file, size, limits)
    text = text[1:] if text.startswith("\ufeff") else text
    composer = _Composer(file, text, limits)
    gc_was_on = gc.isenabled()
    gc.disable()  # the data is acyclic; collecting while ~100k objects appear costs ~25% of the time
    try:
        data = composer.run()
    except RecursionError:
        composer.fail("NS106", f"values are nested more than {limits.max_depth} levels deep", None)
    except UnicodeEncodeError as e:  # a lone surrogate in a str
        composer.fail("NS101", "the text holds a character that UTF-8 cannot encode",
                      _index_loc(file, text, e.start))
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        loc = composer.loc(mark) if mark else None
        problem = e.problem or e.context or "invalid YAML"
        if "maximum nesting depth" in problem:  # libyaml's own limit (1000), met while scanning ahead
            composer.fail("NS106", f"values are nested more than {limits.max_depth} levels deep", loc,
                          ["the YAML parser stopped at its own nesting limit"])
        cm = e.context_mark
        notes = [e.context + (f" at line {cm.line + 1}, column {cm.column + 1}" if cm else "")
                 ] if e.context and e.problem else []
        composer.fail("NS102", problem, loc, notes)
    except yaml.reader.ReaderError as e:
        index = e.position
        if _LIBYAML:  # libyaml counts UTF-8 bytes
            index = len(text.encode("utf-8", "surrogatepass")[:index].decode("utf-8", "ignore"))
        char = f"U+{e.character:04X}" if isinstance(e.character, int) else repr(e.character)
        composer.fail("NS102", f"{e.reason} ({char})", _index_loc(file, text, index))
    except yaml.YAMLError as e:
        composer.fail("NS102", str(e), None)
    finally:
        if gc_was_on:
            gc.enable()
    return Loaded(file, text, data, composer.positions)


def load_file(path: str | os.PathLike, limits: Limits = Limits(), root: str | os.PathLike | None = None) -> Loaded:
    """Read and parse a spec file; raises :class:`NSpecError`. Only a regular file is read, its size
    checked before reading. ``root`` is the project root for the files it names (default: found
    from the file's folder, see :func:`nspec.files.project_root`)."""
    file = os.fsdecode(path)
    try:
        data = files.read_bytes(file, limits.max_bytes)
    except files.FileProblem as e:
        if e.code == "NS105":
            raise _fail("NS105", e.message, SourceLoc(file, 1, 1), {file: ""}) from None
        raise _fail(e.code or "NS100", e.message, None, {}) from None
    loaded = load_text(data, file, limits)
    return dataclasses.replace(loaded, root=str(Path(root).resolve() if root is not None
                                                else files.project_root(Path(file).parent)))
