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
neighbour, and whether a sibling exists, 128 contexts) with an additive prior
of :data:`PRIOR`; the bits of OLD indices adapt to every index of the stream
so far (prior :data:`TREE_PRIOR`), and a bit that would lead above the
largest index so far is not coded.  Everything is coded
with the range coder of the ``constriction`` library (``queue.RangeEncoder``,
32-bit words; ``Categorical`` models of the tokens, ``Bernoulli`` of the
bits, quantized by the library with ``perfect=False``, ``Uniform`` for plain
bits), one symbol at a time in a fixed order, so decoding is one sequential
pass.

Payload (little-endian, after the section's mode byte 3)::

    u8   model      0 (this token model)
    u16  reserved   0
    u32  crc32      CRC-32 of the decoded indices as little-endian u32
    u32  n_words    range coder words that follow
    u32 x n_words   the range code
    zero bytes      padding up to ceil(count / SYMBOLS_PER_BYTE) payload bytes in all

The padding keeps every index stream at least one byte per
:data:`SYMBOLS_PER_BYTE` indices, so a header cannot make the reader allocate
or loop more than the file's size justifies.  The CRC of the decoded indices
catches a corrupt code that still decodes to valid tokens (a range code has
no redundancy of its own), and a library whose quantization of the models
changed.
"""
from __future__ import annotations

import struct
import sys
import zlib
from array import array

import numpy as np

from .errors import BTFFormatError

#: Stream mode byte of a context-coded stream (after :mod:`btfcore.huffman`'s 0, 1, 2).
MODE = 3
#: The token model of this module (the payload's second byte).
MODEL = 0
#: Fewest payload bytes per index (the reader's allocation bound); the writer pads up to it.
SYMBOLS_PER_BYTE = 16
LEFT, UP, SIB, NEXT, NEW, OLD, JUMP = range(7)
TOKEN_NAMES = ("left", "up", "sib", "next", "new", "old", "jump")
N_TOKENS = 7
#: Context of a missing neighbour (first row or first column).
_NONE = N_TOKENS
N_CONTEXTS = (N_TOKENS + 1) ** 2 * 2
#: Additive prior of the adaptive counts (per valid token, per context).
PRIOR = 0.25
#: Additive prior of the bit counts of OLD indices.
TREE_PRIOR = 0.5
#: Levels of the bit tree with adaptive counts (at most 2**17 nodes: 1 MiB of counts whatever the alphabet).
TREE_DEPTH = 16
_HEAD = struct.Struct("<BHII")  # model, reserved, crc32, n_words
#: Bytes of a mode-3 payload before the range code, the mode byte included.
HEAD_BYTES = 1 + _HEAD.size
#: Largest uniform range coded in one symbol (larger ones split into a high and a 16-bit low part).
_UNIFORM_MAX = 1 << 16


def _constriction():
    try:
        import constriction
    except ImportError as e:  # pragma: no cover - a dependency of the package
        raise ImportError("context-coded index streams need the 'constriction' package "
                          "(pip install constriction)") from e
    return constriction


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


class _Model:
    """The adaptive state both directions share, so encoder and decoder compute identical probabilities."""

    def __init__(self, alphabet: int, dims: int, sib):
        self.alphabet = int(alphabet)
        self.dims = int(dims)
        # array, not numpy or a list: fast single elements at 4 bytes a row
        self.sib = array("i", np.asarray(sib, dtype=np.int32).tobytes()) if sib is not None else None
        self.counts = [[0] * N_TOKENS for _ in range(N_CONTEXTS)]
        self.width = max(1, (self.alphabet - 1).bit_length())
        self.depth = min(self.width, TREE_DEPTH)
        self.low = self.width - self.depth  # bits below the tree, coded uniformly
        # counts of 0 and 1 bits per node (node 1 the root, 2n + bit its children), preallocated and
        # bounded (4 bytes a count); array, not numpy: one element at a time is several times faster
        self.n0 = array("I", bytes(4 << (self.depth + 1)))
        self.n1 = array("I", bytes(4 << (self.depth + 1)))
        self.hi = -1

    def state(self, x, tokens, i: int):
        """``(L, U, S, context)`` at flat position ``i`` (-1 for a missing prediction)."""
        d = self.dims
        r, j = divmod(i, d)
        L = int(x[i - 1]) if j > 0 else -1
        U = int(x[i - d]) if r > 0 else -1
        s = int(self.sib[r]) if self.sib is not None else -1
        S = int(x[s * d + j]) if s >= 0 else -1
        cl = int(tokens[i - 1]) if j > 0 else _NONE
        cu = int(tokens[i - d]) if r > 0 else _NONE
        return L, U, S, (cl * (N_TOKENS + 1) + cu) * 2 + (S >= 0)

    def valid(self, L, U, S) -> list:
        hi, a = self.hi, self.alphabet
        n = L + 1
        return [L >= 0, U >= 0 and U != L, S >= 0 and S != L and S != U,
                L >= 0 and n <= hi and n != U and n != S, hi + 1 < a, hi >= 0, hi + 2 < a]

    def token_probs(self, ctx, valid) -> np.ndarray:
        c = self.counts[ctx]
        w = [(c[t] + PRIOR) if valid[t] else 0.0 for t in range(N_TOKENS)]
        tot = sum(w)
        return np.array([v / tot for v in w], dtype=np.float64)

    def p_one(self, node: int) -> float:
        """Probability that the bit at ``node`` is 1 (the parameter of a ``Bernoulli`` model)."""
        n1 = self.n1[node]
        return (n1 + TREE_PRIOR) / (self.n0[node] + n1 + 2 * TREE_PRIOR)

    def learn(self, v: int) -> None:
        """Count ``v``'s top bits along its path in the tree, and raise the largest index so far."""
        node = 1
        n0, n1 = self.n0, self.n1
        for k in range(self.width - 1, self.low - 1, -1):
            if (v >> k) & 1:
                n1[node] += 1
                node = 2 * node + 1
            else:
                n0[node] += 1
                node = 2 * node
        if v > self.hi:
            self.hi = v


def _token(v, L, U, S, hi, valid) -> int:
    if valid[LEFT] and v == L:
        return LEFT
    if valid[UP] and v == U:
        return UP
    if valid[SIB] and v == S:
        return SIB
    if valid[NEXT] and v == L + 1:
        return NEXT
    if v == hi + 1:
        return NEW
    if v <= hi:
        return OLD
    return JUMP


def _uniform_parts(size: int):
    """``[(modulus, weight)]`` a value below ``size`` is split into (high part first)."""
    if size <= _UNIFORM_MAX:
        return [(size, 1)]
    return [(-(-size // _UNIFORM_MAX), _UNIFORM_MAX), (_UNIFORM_MAX, 1)]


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
    c = _constriction()
    Categorical, Uniform, Bernoulli = c.stream.model.Categorical, c.stream.model.Uniform, c.stream.model.Bernoulli
    x = np.asarray(values, dtype=np.int64).ravel()
    count = int(x.size)
    if count and (int(x.min()) < 0 or int(x.max()) >= alphabet):
        raise ValueError(f"indices must lie in [0, {alphabet})")
    if dims < 1 or count % dims:
        raise ValueError(f"{count} indices do not fill rows of {dims}")
    enc = c.stream.queue.RangeEncoder()
    model = _Model(alphabet, dims, sib)
    tokens = array("b", bytes(count))
    xl = x.tolist()
    for i, v in enumerate(xl):
        L, U, S, ctx = model.state(xl, tokens, i)
        valid = model.valid(L, U, S)
        t = _token(v, L, U, S, model.hi, valid)
        enc.encode(t, Categorical(model.token_probs(ctx, valid), perfect=False))
        if t == OLD:
            node, lo = 1, 0
            for k in range(model.width - 1, model.low - 1, -1):
                bit = (v >> k) & 1
                if lo + (1 << k) <= model.hi:  # else the bit is 0: a 1 would lead above the largest index
                    enc.encode(bit, Bernoulli(model.p_one(node), perfect=False))
                lo += bit << k
                node = 2 * node + bit
            if model.low:
                _encode_uniform(enc, Uniform, v - lo, min(model.hi - lo + 1, 1 << model.low))
        elif t == JUMP:
            _encode_uniform(enc, Uniform, v - model.hi - 2, alphabet - model.hi - 2)
        tokens[i] = t
        model.counts[ctx][t] += 1
        model.learn(v)
    words = enc.get_compressed().astype("<u4")
    crc = zlib.crc32(x.astype("<u4").tobytes())
    body = bytes([MODE]) + _HEAD.pack(MODEL, 0, crc, words.size) + words.tobytes()
    return body + bytes(max(0, min_bytes(count) - len(body)))


def _encode_uniform(enc, Uniform, value: int, size: int) -> None:
    for modulus, weight in _uniform_parts(size):
        if modulus > 1:  # a range of one value needs no symbol
            enc.encode(value // weight, Uniform(modulus))
        value %= weight


def min_bytes(count: int) -> int:
    """Fewest bytes a mode-3 payload of ``count`` indices has (mode byte included)."""
    return max(HEAD_BYTES, -(-int(count) // SYMBOLS_PER_BYTE))


def token_counts(values, alphabet: int, dims: int, sib=None) -> dict:
    """How many indices of a stream take each token (what mode 3 codes), by token name."""
    x = np.asarray(values, dtype=np.int64).ravel().tolist()
    model = _Model(alphabet, dims, sib)
    tokens = np.zeros(len(x), dtype=np.int8)
    out = [0] * N_TOKENS
    for i, v in enumerate(x):
        L, U, S, _ = model.state(x, tokens, i)
        t = _token(v, L, U, S, model.hi, model.valid(L, U, S))
        tokens[i] = t
        out[t] += 1
        model.hi = max(model.hi, v)  # (the bit counts do not decide tokens)
    return dict(zip(TOKEN_NAMES, out))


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
        padding, a token or bucket that cannot occur there, an index beyond the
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
                             str(model_id))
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
    if n_words == 0:
        raise BTFFormatError(path, field, f"code words for {count} indices", "none")
    c = _constriction()
    Categorical, Uniform, Bernoulli = c.stream.model.Categorical, c.stream.model.Uniform, c.stream.model.Bernoulli
    words = np.frombuffer(buf[HEAD_BYTES:code_end], dtype="<u4").astype(np.uint32)
    dec = c.stream.queue.RangeDecoder(words)
    model = _Model(alphabet, dims, sib)
    # array, not numpy, while decoding: one element at a time is several times faster (4 + 1 bytes an index)
    x = array("I", bytes(4 * count))
    tokens = array("b", bytes(count))

    def fail(what, found):
        raise BTFFormatError(path, field, what, found)

    try:
        for i in range(count):
            L, U, S, ctx = model.state(x, tokens, i)
            valid = model.valid(L, U, S)
            t = int(dec.decode(Categorical(model.token_probs(ctx, valid), perfect=False)))
            if not 0 <= t < N_TOKENS or not valid[t]:
                fail("a token possible at its position", f"token {t} at index {i}")
            hi = model.hi
            if t == LEFT:
                v = L
            elif t == UP:
                v = U
            elif t == SIB:
                v = S
            elif t == NEXT:
                v = L + 1
            elif t == NEW:
                v = hi + 1
            elif t == OLD:
                node, v = 1, 0
                for k in range(model.width - 1, model.low - 1, -1):
                    bit = 0
                    if v + (1 << k) <= hi:
                        bit = int(dec.decode(Bernoulli(model.p_one(node), perfect=False)))
                        if bit not in (0, 1):
                            fail("a bit", f"{bit} at index {i}")
                    v += bit << k
                    node = 2 * node + bit  # v <= hi: a 1 is only read where it stays at most hi
                if model.low:
                    size = min(hi - v + 1, 1 << model.low)
                    w = _decode_uniform(dec, Uniform, size)
                    if w >= size:
                        fail(f"an index at most {hi}", f"{v + w} at index {i}")
                    v += w
            else:
                size = alphabet - hi - 2
                w = _decode_uniform(dec, Uniform, size)
                if w >= size:
                    fail(f"an index below {alphabet}", f"{hi + 2 + w} at index {i}")
                v = hi + 2 + w
            x[i] = v
            tokens[i] = t
            model.counts[ctx][t] += 1
            model.learn(v)
    except BTFFormatError:
        raise
    except (ValueError, RuntimeError, AssertionError, OverflowError) as e:  # the library's own refusal
        raise BTFFormatError(path, field, "a decodable range code", f"{type(e).__name__}: {e}"[:120]) from None
    if not dec.maybe_exhausted():
        raise BTFFormatError(path, field, f"a range code ending with its {n_words} words", "words left over")
    del tokens
    x = np.frombuffer(x, dtype=np.uint32)  # a view of the array: no copy
    got = zlib.crc32(x if sys.byteorder == "little" else x.astype("<u4"))
    if got != crc:
        raise BTFFormatError(path, f"{field}.crc32", f"decoded indices with CRC-32 {crc:08x}", f"{got:08x}")
    return x


def _decode_uniform(dec, Uniform, size: int) -> int:
    value = 0
    for modulus, weight in _uniform_parts(size):
        if modulus > 1:
            value += int(dec.decode(Uniform(modulus))) * weight
    return value
