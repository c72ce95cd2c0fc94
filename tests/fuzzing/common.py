"""Mutators shared by the formats: JSON trees, the 16-byte prefix of ``.mlvq``/``.btfc``, raw bytes."""
from __future__ import annotations

import struct
import zlib

from . import values

PREFIX = struct.Struct("<4sHHII")


def weighted(rnd, table):
    """Pick from ``[(item, weight), ...]``."""
    r = rnd.uniform(0, sum(w for _, w in table))
    for item, w in table:
        r -= w
        if r <= 0:
            return item
    return table[-1][0]


# ------------------------------------------------------------------ JSON trees
def leaves(obj, path=()):
    """Paths of every leaf and every container below the root of a JSON value."""
    if isinstance(obj, dict):
        if path:
            yield path
        for k, v in obj.items():
            yield from leaves(v, path + (k,))
    elif isinstance(obj, list):
        if path:
            yield path
        for i, v in enumerate(obj):
            yield from leaves(v, path + (i,))
    else:
        yield path


def parent(tree, path):
    node = tree
    for k in path[:-1]:
        node = node[k]
    return node


def edit_leaf(rnd, tree) -> tuple:
    """Set one value anywhere in ``tree`` to a hostile JSON value; returns ``(path, new)``."""
    path = rnd.choice(list(leaves(tree)))
    node = parent(tree, path)
    node[path[-1]] = new = values.json_value(rnd, node[path[-1]])
    return path, new


def edit_key(rnd, tree) -> str:
    """Delete, duplicate or rename one key (or list element) anywhere in ``tree``."""
    path = rnd.choice(list(leaves(tree)))
    node = parent(tree, path)
    key = path[-1]
    op = rnd.choice(["delete", "add", "rename"])
    if isinstance(node, list):
        if op == "delete":
            del node[key]
        else:
            node.insert(key, node[key])
    elif op == "delete":
        del node[key]
    elif op == "add":
        node[f"{key}_extra"] = node[key]
    else:
        node[str(key).upper()] = node.pop(key)
    return f"{'.'.join(map(str, path))}: {op}"


def shuffle_keys(rnd, tree) -> str:
    """Reorder the keys of the top-level object (legal JSON, the same header)."""
    items = list(tree.items())
    rnd.shuffle(items)
    tree.clear()
    tree.update(items)
    return "keys reordered"


# ------------------------------------------------------------------ the 16-byte prefix + JSON header
def prefix_field(rnd, blob: bytes) -> tuple[bytes, str]:
    """Magic, version, reserved, header length or header CRC set to an edge value (nothing re-signed)."""
    if len(blob) < PREFIX.size:
        return blob + b"\0", "prefix: too short, one byte added"
    b = bytearray(blob)
    field = rnd.choice(["magic", "version", "reserved", "length", "crc"])
    if field == "magic":
        b[rnd.randrange(4)] ^= rnd.randint(1, 255)
        return bytes(b), "prefix magic"
    off, fmt = {"version": (4, "H"), "reserved": (6, "H"), "length": (8, "I"), "crc": (12, "I")}[field]
    old = struct.unpack_from("<" + fmt, b, off)[0]
    new = values.uint(rnd, old, 8 * struct.calcsize(fmt))
    struct.pack_into("<" + fmt, b, off, new)
    return bytes(b), f"prefix {field} = {new}"


def header_text(rnd, blob: bytes, align: int = 0) -> tuple[bytes, str]:
    """Edit the raw JSON text and re-sign it: broken syntax, deep nesting, huge numbers, duplicate keys.

    ``align``: the data after the header starts at a multiple of it (``.btfc``); the padding is redone.
    """
    if len(blob) < PREFIX.size:
        return blob, "header text: file too short"
    magic, version, reserved, hlen, _ = PREFIX.unpack_from(blob)
    raw = bytearray(blob[PREFIX.size:PREFIX.size + hlen])
    start = PREFIX.size + hlen
    if align:
        start += (-start) % align
    body = blob[start:]
    op = rnd.choice(["flip", "cut", "nest", "number", "duplicate key", "bom", "trailing", "utf16"])
    if op == "flip" and raw:
        for _ in range(rnd.randint(1, 3)):
            raw[rnd.randrange(len(raw))] ^= rnd.randint(1, 255)
    elif op == "cut":
        del raw[rnd.randrange(len(raw) + 1):]
    elif op == "nest":
        depth = rnd.choice([10, 100, 999, 1000, 5000, 100000])
        k = raw.rfind(b'"metadata":')
        if k >= 0:  # "deep": [[[...]]], "metadata": ...
            raw[k:k] = b'"deep":' + b"[" * depth + b"]" * depth + b","
    elif op == "number":
        digits = [m for m in range(len(raw)) if raw[m:m + 1].isdigit()] or [min(1, len(raw))]
        k = rnd.choice(digits)
        raw[k:k] = rnd.choice([b"9" * 400, b"1e400", b"e99", b".5e-400", b"0" * 5000, b"-"])
    elif op == "duplicate key":
        raw[1:1] = rnd.choice([b'"scheme":9,', b'"kind":"x",', b'"shape":[],', b'"hdr":1,'])
    elif op == "bom":
        raw[0:0] = b"\xef\xbb\xbf"
    elif op == "utf16":
        raw = bytearray(bytes(raw).decode("latin-1").encode("utf-16"))
    else:
        raw += rnd.choice([b" ", b"\0", b"{}", b"x" * 100])
    raw = bytes(raw)
    head = PREFIX.pack(magic, version, reserved, len(raw), zlib.crc32(raw)) + raw
    if align:
        head += b"\0" * ((-len(head)) % align)
    return head + body, f"header text: {op}"


def raw_bytes(rnd, blob: bytes) -> tuple[bytes, str]:
    """Truncation, extension, insertion, deletion, duplication or flips anywhere."""
    op = rnd.choice(["cut", "extend", "insert", "delete", "flip", "duplicate"])
    n = len(blob)
    i = rnd.randrange(n + 1)
    chunk = bytes(rnd.getrandbits(8) for _ in range(rnd.choice([1, 2, 4, 8, 16, 64, 1000])))
    if op == "cut":
        return blob[:i], f"cut at {i} of {n}"
    if op == "extend":
        return blob + chunk, f"extend by {len(chunk)}"
    if op == "insert":
        return blob[:i] + chunk + blob[i:], f"insert {len(chunk)} at {i}"
    if op == "delete":
        return blob[:i] + blob[i + len(chunk):], f"delete {len(chunk)} at {i}"
    if op == "duplicate":
        j = min(n, i + len(chunk))
        return blob[:j] + blob[i:j] + blob[j:], f"duplicate {i}..{j}"
    if not n:
        return blob, "flip: empty"
    b = bytearray(blob)
    for _ in range(rnd.randint(1, 8)):
        b[rnd.randrange(n)] ^= rnd.randint(1, 255)
    return bytes(b), "raw flips"


def mutate_parts(rnd, blob: bytes, parts_class, part_mutators, file_mutators) -> tuple[bytes, str]:
    """One to three mutations, each either of the parsed parts (re-joined, re-signed) or of the whole file.

    ``parts_class(blob)`` parses, ``.join()`` serializes; a blob an earlier mutation left
    unparseable gets raw byte mutations instead.
    """
    how = []
    part_fns = {fn for fn, _ in part_mutators}
    for _ in range(rnd.choice([1, 1, 1, 2, 2, 3])):
        fn = weighted(rnd, part_mutators + file_mutators)
        if fn in part_fns:
            try:
                parts = parts_class(blob)
            except Exception:  # noqa: BLE001  (an earlier mutation broke the structure: mutate bytes)
                fn = raw_bytes
            else:
                try:
                    how.append(fn(rnd, parts))
                    blob = parts.join()
                except (KeyError, TypeError, IndexError, ValueError, AttributeError, OverflowError):
                    how.append(f"{fn.__name__}: not applicable")
                continue
        blob, h = fn(rnd, blob)
        how.append(h)
    return blob, "; ".join(how)
