"""Mutated copies of valid files for the fuzz tests, and what a reader may do with them.

A reader given any of them must return a correct result or raise one of USER_ERRORS, which
the command line prints as one line with exit status 2: never another exception (a
traceback) and never a hang (each test is bounded by its examples)."""

from __future__ import annotations

from hypothesis import strategies as st

from dipa.errors import UserInputError
from sumo_scenarios.errors import ScenarioError

USER_ERRORS = (UserInputError, ScenarioError)

# bytes that break parsers in distinct ways: NUL, a lone UTF-8 continuation byte, quotes,
# separators, a newline, digits and signs, a huge exponent
NASTY = [b"\x00", b"\x80", b"\xff", b'"', b"'", b",", b";", b"\n", b"\r\n", b"-", b"9", b"e309", b"nan", b"inf",
         b"<", b">", b"&", b"{", b"}", b"[", b"]", b":", b" ", b"\t"]


@st.composite
def mutated(draw, original: bytes) -> bytes:
    """`original` with one to three edits: truncation, a deleted or duplicated span, bytes
    overwritten or inserted (nasty ones or random)."""
    data = bytearray(original)
    for _ in range(draw(st.integers(1, 3))):
        n = len(data)
        kind = draw(st.sampled_from(["truncate", "delete", "duplicate", "overwrite", "insert"]))
        at = draw(st.integers(0, max(n - 1, 0)))
        if kind == "truncate":
            del data[at:]
        elif kind == "delete":
            del data[at:at + draw(st.integers(1, 64))]
        elif kind == "duplicate":
            span = bytes(data[at:at + draw(st.integers(1, 256))])
            data[at:at] = span
        else:
            new = draw(st.one_of(st.sampled_from(NASTY), st.binary(min_size=1, max_size=8)))
            if kind == "overwrite":
                data[at:at + len(new)] = new
            else:
                data[at:at] = new
    return bytes(data)


# values a JSON field may be replaced by: every JSON type, edge numbers, wrong-shaped lists
JSON_VALUES = st.one_of(
    st.none(), st.booleans(), st.integers(-2**40, 2**40), st.sampled_from([0, -1, 1e308, -1e308, 1e-320, 2**31]),
    st.floats(allow_nan=False, allow_infinity=False), st.text(max_size=12),
    st.sampled_from(["../../etc/passwd", "/tmp/x", "NaN", "Infinity", ""]),
    st.lists(st.integers(-3, 3), max_size=3), st.dictionaries(st.text(max_size=4), st.integers(), max_size=2))


@st.composite
def json_edited(draw, original: object) -> object:
    """`original` (a JSON document) with one to three fields replaced, removed or added,
    at any depth."""
    import copy

    doc = copy.deepcopy(original)
    for _ in range(draw(st.integers(1, 3))):
        parent, key = _pick(draw, doc)
        if parent is None:
            return draw(JSON_VALUES)
        action = draw(st.sampled_from(["replace", "remove", "add"]))
        if action == "replace":
            parent[key] = draw(JSON_VALUES)
        elif action == "remove":
            del parent[key]
        elif isinstance(parent, dict):
            parent[draw(st.text(max_size=6))] = draw(JSON_VALUES)
        else:
            parent.insert(key, draw(JSON_VALUES))
    return doc


def _pick(draw, doc: object):
    """A (container, key) somewhere in `doc`, found by walking down from the top."""
    parent, key = None, None
    node = doc
    while isinstance(node, (dict, list)) and node:
        keys = list(node) if isinstance(node, dict) else list(range(len(node)))
        key = draw(st.sampled_from(keys))
        parent = node
        if not draw(st.booleans()):
            break
        node = node[key]
    return parent, key


def written(tmp_path_factory, name: str, data: bytes):
    """`data` as a file called `name` in a fresh temporary folder; its path."""
    path = tmp_path_factory.mktemp("fuzz") / name
    path.write_bytes(data)
    return path


def accepted(read, *args):
    """What `read(*args)` returns, or None where it refuses with one of USER_ERRORS."""
    try:
        return read(*args)
    except USER_ERRORS:
        return None
