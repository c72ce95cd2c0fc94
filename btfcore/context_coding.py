"""Context-coded index streams (stream mode 3): an adaptive range code of tokens predicted from neighbours.

The Huffman modes of :mod:`btfcore.huffman` code every index on its own (or
its difference to the one before).  Neighbouring texels and neighbouring
directions of one entry pick related entries, and the encoder creates
entries in order, so most indices of a stream are one of a few predictions.
Mode 3 codes, for index ``i`` of a stream laid out as ``rows x dims`` (the
texel grid ``H x W``, or a codebook's ``entries x dim``), which prediction
it is:

====== ===========================================================================
token  the index is ...
====== ===========================================================================
LEFT   the one before it in its row, ``x[r, j - 1]``
UP     the one above it, ``x[r - 1, j]`` (the same component of the previous entry)
SIB    the parent's sibling's: ``x[s, j]``, where row ``s`` is what the parent stream
       holds one position before the first reference to row ``r`` (a neighbouring
       texel's or direction's entry); only where ``s < r``
NEXT   one above the left one, ``x[r, j - 1] + 1``, where that is not above the largest
NEW    one above the largest index so far (the encoder's next new entry)
OLD    any other index at most the largest so far: coded bit by bit, most significant
       first, each bit with adaptive counts of the indices so far that share the bits
       above it (a binary tree over the alphabet, so frequent entries cost little);
       below the tree's :data:`TREE_DEPTH` levels the remaining bits are uniform
JUMP   larger than NEW: coded uniformly over the indices left above it
====== ===========================================================================

A prediction is only a candidate where it exists and differs from the ones
before it in this order, so every index has exactly one token.  The token's
probabilities adapt: counts per context (the tokens of the left and the upper
neighbour, and whether a sibling exists, 128 contexts), each possible token
at frequency ``4 count + 1`` (a prior of 1/4), a context's counts halved once
its frequencies could exceed :data:`TOKEN_TOTAL`; a bit of an OLD index is a
1 with frequency ``(n1 + 1/2) / (n0 + n1 + 1)`` of :data:`BIT_TOTAL` (counts of
every index of the stream so far through that tree node), and a bit that
would lead above the largest index so far is not coded.  Uniform values of
more than :data:`UNIFORM_MAX` split into a high and a 16-bit low part.  All
of it goes through the byte-wise range coder of this module (LZMA's scheme:
32-bit range, carry propagation; integer frequencies, so encoder and decoder
compute the same ones on every machine), compiled with numba: one sequential
pass of about 0.1 µs an index each way.

Payload (little-endian, after the section's mode byte 3)::

    u8   model      1 (this token model and coder)
    u16  reserved   0
    u32  crc32      CRC-32 of the decoded indices as little-endian u32
    u32  n_words    words of 4 bytes that follow
    u8 x 4 n_words  the range code (its first byte 0), zero bytes up to the word
    zero bytes      padding up to ceil(count / SYMBOLS_PER_BYTE) payload bytes in all

The padding keeps every index stream at least one byte per
:data:`SYMBOLS_PER_BYTE` indices, so a header cannot make the reader allocate
or loop more than the file's size justifies.  The CRC of the decoded indices
catches a corrupt code that still decodes to valid tokens (a range code has
no redundancy of its own).  Another model byte is refused; the error names
model 0 (the same tokens through the ``constriction`` library's coder) as a
file to compress again.
"""
from __future__ import annotations

import struct
import sys
import zlib

import numpy as np

from .errors import BTFFormatError

#: Stream mode byte of a context-coded stream (after :mod:`btfcore.huffman`'s 0, 1, 2).
MODE = 3
#: The token model and coder of this module (the payload's second byte).
MODEL = 1
#: Fewest payload bytes per index (the reader's allocation bound); the writer pads up to it.
SYMBOLS_PER_BYTE = 16
LEFT, UP, SIB, NEXT, NEW, OLD, JUMP = range(7)
TOKEN_NAMES = ("left", "up", "sib", "next", "new", "old", "jump")
N_TOKENS = 7
#: Context of a missing neighbour (first row or first column).
_NONE = N_TOKENS
N_CONTEXTS = (N_TOKENS + 1) ** 2 * 2
#: Largest total of a context's token frequencies (``4 count + 1`` each): its counts are halved beyond.
TOKEN_TOTAL = 1 << 16
#: Total of a tree bit's two frequencies.
BIT_TOTAL = 1 << 12
#: Levels of the bit tree with adaptive counts (at most 2**17 nodes: 1 MiB of counts whatever the alphabet).
TREE_DEPTH = 16
_HEAD = struct.Struct("<BHII")  # model, reserved, crc32, n_words
#: Bytes of a mode-3 payload before the range code, the mode byte included.
HEAD_BYTES = 1 + _HEAD.size
#: Largest uniform range coded in one symbol (larger ones split into a high and a 16-bit low part).
UNIFORM_MAX = 1 << 16


def sibling_rows(parent, parent_dims: int, rows: int) -> np.ndarray:
    """Row ``s`` whose component ``j`` predicts row ``r``'s (token SIB), or -1, for every row ``r``.

    ``parent`` is the flat stream that indexes this stream's rows.  The first
    position ``q`` holding ``r`` is found, and ``s = parent[q - 1]``, the entry
    the parent's previous position holds (a neighbouring direction's, texel's or
    entry's), is the sibling if ``s < r`` (already decoded); else -1.
    ``parent_dims`` (indices per parent row) is kept for the callers' symmetry:
    the previous position is a neighbour across rows too.

    Examples
    --------
    >>> sibling_rows(np.array([0, 1, 2, 1, 3, 0]), 3, 4).tolist()
    [-1, 0, 1, 1]
    """
    out = np.full(int(rows), -1, dtype=np.int32)
    if parent is None or parent_dims < 1:
        return out
    p = np.asarray(parent).ravel()
    n = int(p.size)
    if n == 0 or rows == 0:
        return out
    # first position of every row in the parent (n where none), in 4-byte integers: the reader's bound
    kind = np.int32 if n < 2 ** 31 else np.int64
    first = np.full(int(rows), n, dtype=kind)
    inside = p < rows
    np.minimum.at(first, p[inside], np.arange(n, dtype=kind)[inside])
    r = np.flatnonzero((first > 0) & (first < n))
    s = p[first[r] - 1].astype(np.int64)
    keep = s < r
    out[r[keep]] = s[keep]
    return out


def _tree(alphabet: int):
    """``(width, depth)``: bits of an index and levels of the bit tree with adaptive counts."""
    width = max(1, (int(alphabet) - 1).bit_length())
    return width, min(width, TREE_DEPTH)


def _sib(sib, rows: int) -> np.ndarray:
    """``sib`` as the compiled coder reads it (no bounds checks there): one row each, each below its own row."""
    if sib is None:
        return np.zeros(0, np.int32)
    sib = np.ascontiguousarray(sib, np.int32).ravel()
    if sib.size != rows or (sib >= np.arange(rows)).any() or (sib < -1).any():
        raise ValueError(f"siblings must be {rows} rows, each -1 or below its own row (sibling_rows)")
    return sib


def encode(values, alphabet: int, dims: int, sib=None) -> bytes:
    """The mode-3 payload of an index stream, the mode byte first.

    Parameters
    ----------
    values : array_like of int
        The indices, each below ``alphabet``, ``count`` of them (a multiple of ``dims``).
    alphabet : int
        Size of the codebook they index.
    dims : int
        Indices per row (the texel grid's width, or the codebook's dimension).
    sib : ndarray or None
        :func:`sibling_rows` of this stream (``None``: no parent stream).
    """
    x = np.ascontiguousarray(np.asarray(values).ravel(), np.int64)
    count = int(x.size)
    if count and (int(x.min()) < 0 or int(x.max()) >= alphabet):
        raise ValueError(f"indices must lie in [0, {alphabet})")
    if dims < 1 or count % dims:
        raise ValueError(f"{count} indices do not fill rows of {dims}")
    from .range_code import encode_stream

    code = np.zeros(0, np.uint8)
    if count:
        code = encode_stream(x, np.int64(alphabet), np.int64(dims), _sib(sib, count // dims), *_tree(alphabet))
    n_words = -(-len(code) // 4)
    crc = zlib.crc32(x.astype("<u4").tobytes())
    body = bytes([MODE]) + _HEAD.pack(MODEL, 0, crc, n_words) + code.tobytes() + bytes(4 * n_words - len(code))
    return body + bytes(max(0, min_bytes(count) - len(body)))


def min_bytes(count: int) -> int:
    """Fewest bytes a mode-3 payload of ``count`` indices has (mode byte included)."""
    return max(HEAD_BYTES, -(-int(count) // SYMBOLS_PER_BYTE))


def token_counts(values, alphabet: int, dims: int, sib=None) -> dict:
    """How many indices of a stream take each token (what mode 3 codes), by token name."""
    x = np.ascontiguousarray(np.asarray(values).ravel(), np.int64)
    from .range_code import count_tokens

    out = np.zeros(N_TOKENS, np.int64)
    count_tokens(x, np.int64(alphabet), np.int64(dims), _sib(sib, x.size // max(1, dims)), out)
    return dict(zip(TOKEN_NAMES, out.tolist()))


def decode(buf, count: int, alphabet: int, dims: int, sib=None, path=None, field: str = "stream") -> np.ndarray:
    """Read a mode-3 payload written by :func:`encode` (``buf`` from its mode byte on).

    Returns
    -------
    ndarray (count,) uint32
        Every value below ``alphabet``.

    Raises
    ------
    BTFFormatError
        Naming ``path`` and ``field``: a wrong size, model, reserved field or
        padding, a symbol or bucket that cannot occur there, an index beyond the
        alphabet, a code that does not end where its words do, or decoded
        indices whose CRC-32 differs from the stored one.
    """
    buf = memoryview(buf).cast("B")
    if len(buf) < HEAD_BYTES:
        raise BTFFormatError(path, field, f"at least {HEAD_BYTES} bytes (context-coded fields)", f"{len(buf)} bytes")
    if buf[0] != MODE:
        raise BTFFormatError(path, f"{field}.mode", str(MODE), str(buf[0]))
    model_id, reserved, crc, n_words = _HEAD.unpack_from(buf, 1)
    if model_id != MODEL:
        raise BTFFormatError(path, f"{field}.model", f"{MODEL} (the token model of btfcore.context_coding)",
                             str(model_id) + (" (the constriction coder of earlier files: compress again)"
                                              if model_id == 0 else ""))
    if reserved != 0:
        raise BTFFormatError(path, f"{field}.reserved", "0", str(reserved))
    if dims < 1 or count % dims:
        raise BTFFormatError(path, field, f"rows of {dims} indices", f"{count} indices")
    code_end = HEAD_BYTES + 4 * n_words
    want = max(code_end, min_bytes(count))
    if len(buf) != want:
        raise BTFFormatError(path, field, f"{want} bytes ({n_words} code words, padded to "
                             f"{min_bytes(count)} for {count} indices)", f"{len(buf)} bytes")
    if any(buf[code_end:]):
        raise BTFFormatError(path, f"{field}.padding", "zero bytes", "non-zero bytes")
    if count == 0:
        if n_words:
            raise BTFFormatError(path, field, "no code words for an empty stream", f"{n_words}")
        return np.zeros(0, dtype=np.uint32)
    code = np.frombuffer(buf[HEAD_BYTES:code_end], dtype=np.uint8)
    if n_words == 0 or code[0] != 0:
        raise BTFFormatError(path, field, f"a range code for {count} indices (its first byte 0)",
                             "none" if n_words == 0 else f"first byte {code[0]}")
    from .range_code import decode_stream

    x = np.zeros(count, np.uint32)
    if alphabet < 1:
        raise BTFFormatError(path, field, "indices into a codebook with entries", f"{count} into an empty one")
    status, at, used, past = decode_stream(code, np.int64(count), np.int64(alphabet), np.int64(dims),
                                           _sib(sib, count // dims), *_tree(alphabet), x)
    if status == 1:
        raise BTFFormatError(path, field, "a decodable range code", f"a symbol outside its range at index {at}")
    if status == 2:
        raise BTFFormatError(path, field, f"indices below {alphabet}, old ones at most the largest so far",
                             f"one beyond at index {at}")
    if past or used <= len(code) - 4 or any(code[used:]):
        raise BTFFormatError(path, field, f"a range code ending with its {n_words} words",
                             f"{used} bytes read of {len(code)}")
    got = zlib.crc32(x if sys.byteorder == "little" else x.astype("<u4"))
    if got != crc:
        raise BTFFormatError(path, f"{field}.crc32", f"decoded indices with CRC-32 {crc:08x}", f"{got:08x}")
    return x
