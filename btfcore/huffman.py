"""Index stream coding: fixed-width bit packing, canonical Huffman codes of the indices, or of their differences.

Every codebook's index stream (mlvq-reference.md section 7, "HC") is stored
either fixed-width, at :func:`btfcore.quantize.index_bits` of its child
codebook, or Huffman coded with a canonical code whose tree is serialized as
code lengths: of the indices themselves (the paper's HC), or of the
differences between consecutive indices, modulo the codebook size.  The
encoder creates an entry's children just before the entry, so consecutive
indices of the upper streams mostly differ by one: there the differences
code in a bit or two where the indices, almost each used once, do not
compress at all.  :func:`plan` picks the smallest of the three;
:func:`encode_stream` writes that choice and :func:`decode_stream` reads it
back, validating every field.

Bits are packed most significant bit first (``np.packbits`` order).  Layout of
one stream payload (also in ``docs/format.md``)::

    u8   mode            0 = fixed width, 1 = Huffman, 2 = Huffman of differences
    mode 0:
         ceil(count * w / 8) bytes    indices, w = index_bits(alphabet) bits each
    mode 1 and 2 (all little-endian; mode 2 codes d_i = (v_i - v_{i-1}) mod alphabet, v_{-1} = 0):
         u8   max_len    longest code, 1 .. MAX_LEN
         u8   tree_mode  0 = dense, 1 = sparse
         u16  reserved   0
         u32  sync       symbols per sync chunk, always sync_for(count)
         u32  tree_bytes
         tree_bytes      code lengths (see below)
         u32 x (K - 1)   bit offset of chunks 1 .. K-1 in the coded bits, K = ceil(count / sync)
         rest            coded bits, zero padded to a whole byte

Tree, dense: ``alphabet`` code lengths of :data:`LEN_BITS` bits each (0 =
unused symbol), ``ceil(5 * alphabet / 8)`` bytes.  Tree, sparse: ``u32 k``,
then the ``k`` used symbols in ascending order at ``w`` bits each (padded to a
byte), then their ``k`` lengths at 5 bits each (padded to a byte):
``4 + ceil(k w / 8) + ceil(5 k / 8)`` bytes.  The smaller of the two is written.

The sync offsets let the decoder run all chunks side by side with numpy (one
vectorized step per symbol of a chunk instead of one Python step per symbol);
they cost ``4 (K - 1)`` bytes, with ``K <= 1024`` up to a million symbols
(about 0.3 % of the coded bits), and are counted in the Huffman size.  Streams
of at most four chunks (a few thousand symbols) are decoded symbol by symbol in
plain Python instead, which is faster there than one numpy step per symbol.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from .errors import BTFFormatError
from .quantize import index_bits

#: Longest code length allowed (codes are length-limited to this).
MAX_LEN = 24
#: Bits per serialized code length (lengths 0 .. 24 fit in 5 bits).
LEN_BITS = 5
FIXED, HUFFMAN, DELTA = 0, 1, 2
#: Stream modes as the header names them (informative; the payload's mode byte decides).
MODE_NAMES = {FIXED: "fixed", HUFFMAN: "huffman", DELTA: "delta-huffman"}
DENSE, SPARSE = 0, 1
#: Minimum symbols per sync chunk; streams above a million symbols use at most 1024 chunks.
MIN_SYNC = 1024
MAX_CHUNKS = 1024
_HUFF_HEAD = struct.Struct("<BBHII")  # max_len, tree_mode, reserved, sync, tree_bytes
#: Bytes of the Huffman fields before the tree (after the mode byte).
FIELD_BYTES = _HUFF_HEAD.size
#: Values per chunk when packing bits (a multiple of 8, so chunks stay byte aligned).
_PACK_CHUNK = 1 << 18


# ------------------------------------------------------------------ bit packing
def packed_bytes(count: int, width: int) -> int:
    """Bytes of ``count`` values at ``width`` bits each, padded to a whole byte."""
    return (int(count) * int(width) + 7) // 8


def pack_bits(values, width: int) -> bytes:
    """Pack non-negative integers below ``2**width`` at ``width`` bits each, MSB first.

    Parameters
    ----------
    values : array_like of int
    width : int
        1 to 32.

    Returns
    -------
    bytes
        ``packed_bytes(len(values), width)`` bytes; the last byte is zero padded.
    """
    if not 1 <= width <= 32:
        raise ValueError(f"width must be 1..32, got {width}")
    v = np.asarray(values).ravel()
    if v.size and (int(v.min()) < 0 or int(v.max()) >= (1 << width)):
        raise ValueError(f"values must lie in [0, 2**{width})")
    out = []
    for i in range(0, v.size, _PACK_CHUNK):
        chunk = v[i:i + _PACK_CHUNK].astype(">u4")
        bits = np.unpackbits(chunk.view(np.uint8).reshape(-1, 4), axis=1)[:, 32 - width:]
        out.append(np.packbits(bits.ravel()).tobytes())
    return b"".join(out)


def unpack_bits(buf, count: int, width: int) -> np.ndarray:
    """Inverse of :func:`pack_bits`: ``count`` values (uint32) from the start of ``buf``.

    ``buf`` must hold at least ``packed_bytes(count, width)`` bytes (the caller
    checks this against the file, so nothing is allocated beyond what the file holds).
    """
    if not 1 <= width <= 32:
        raise ValueError(f"width must be 1..32, got {width}")
    raw = np.frombuffer(buf, dtype=np.uint8, count=packed_bytes(count, width))
    out = np.empty(count, dtype=np.uint32)
    step = _PACK_CHUNK * width // 8
    for j, i in enumerate(range(0, count, _PACK_CHUNK)):
        n = min(_PACK_CHUNK, count - i)
        bits = np.unpackbits(raw[j * step:j * step + packed_bytes(n, width)])[:n * width].reshape(n, width)
        full = np.zeros((n, 32), dtype=np.uint8)
        full[:, 32 - width:] = bits
        out[i:i + n] = np.packbits(full, axis=1).view(">u4").ravel()
    return out


# ------------------------------------------------------------------ code lengths
def _minimum_redundancy(weights: list) -> list:
    """Huffman code lengths of ascending positive weights, in place (Moffat & Katajainen 1995).

    Three linear passes over one array: parent pointers, internal node depths,
    leaf depths.  Returns lengths in the same (ascending weight) order, so
    they are non-increasing.
    """
    A = weights
    n = len(A)
    A[0] += A[1]
    root, leaf = 0, 2
    for nxt in range(1, n - 1):
        if leaf >= n or A[root] < A[leaf]:
            A[nxt] = A[root]
            A[root] = nxt
            root += 1
        else:
            A[nxt] = A[leaf]
            leaf += 1
        if leaf >= n or (root < nxt and A[root] < A[leaf]):
            A[nxt] += A[root]
            A[root] = nxt
            root += 1
        else:
            A[nxt] += A[leaf]
            leaf += 1
    A[n - 2] = 0
    for nxt in range(n - 3, -1, -1):
        A[nxt] = A[A[nxt]] + 1
    avail, used, depth, root, nxt = 1, 0, 0, n - 2, n - 1
    while avail > 0:
        while root >= 0 and A[root] == depth:
            used += 1
            root -= 1
        while avail > used:
            A[nxt] = depth
            nxt -= 1
            avail -= 1
        avail, depth, used = 2 * used, depth + 1, 0
    return A


def _limit_counts(bl_count: list, max_len: int) -> list:
    """Move leaves above ``max_len`` up, keeping the Kraft sum at one (JPEG, Annex K.3).

    Two sibling leaves at the deepest level ``i`` are removed, their parent
    becomes a leaf at ``i - 1``, and a leaf at some level ``j < i - 1`` becomes
    the parent of two leaves at ``j + 1``.
    """
    bits = list(bl_count)
    for i in range(len(bits) - 1, max_len, -1):
        while bits[i] > 0:
            j = i - 2
            while bits[j] == 0:
                j -= 1
            bits[i] -= 2
            bits[i - 1] += 1
            bits[j + 1] += 2
            bits[j] -= 1
    return bits[:max_len + 1]


def code_lengths(freq, max_len: int = MAX_LEN) -> np.ndarray:
    """Length-limited Huffman code lengths for symbol frequencies.

    Parameters
    ----------
    freq : array_like of int, shape (alphabet,)
        Occurrences of every symbol; symbols with zero frequency get length 0.
    max_len : int
        Longest code allowed (1 to :data:`MAX_LEN`).

    Returns
    -------
    ndarray of uint8, shape (alphabet,)
        An optimal code when no length exceeds ``max_len``; otherwise lengths
        are limited as in JPEG (Annex K.3), which keeps the code complete.
        A single used symbol gets length 1.

    Raises
    ------
    ValueError
        More used symbols than ``2**max_len``.
    """
    freq = np.asarray(freq, dtype=np.int64)
    lengths = np.zeros(freq.shape[0], dtype=np.uint8)
    used = np.flatnonzero(freq)
    if used.size == 0:
        return lengths
    if used.size == 1:
        lengths[used] = 1
        return lengths
    if used.size > (1 << max_len):
        raise ValueError(f"{used.size} symbols cannot be coded in {max_len} bits")
    order = used[np.argsort(freq[used], kind="stable")]       # ascending frequency
    lens = np.array(_minimum_redundancy(freq[order].tolist()), dtype=np.int64)
    if lens.max() > max_len:
        counts = _limit_counts(np.bincount(lens).tolist(), max_len)
        # Most frequent symbols (the end of ``order``) get the shortest codes.
        lens = np.repeat(np.arange(max_len + 1), counts)[::-1][:order.size]
    lengths[order] = lens
    return lengths


def kraft_ok(lengths) -> bool:
    """Whether code lengths (0 = unused) satisfy Kraft's inequality, i.e. a prefix code exists."""
    lengths = np.asarray(lengths, dtype=np.int64)
    used = lengths[lengths > 0]
    if used.size == 0:
        return True
    top = int(used.max())
    return int(np.sum(np.left_shift(np.int64(1), top - used))) <= (1 << top)


@dataclass
class Canonical:
    """A canonical code: symbols sorted by (length, symbol), with per-length first codes.

    Attributes
    ----------
    order : ndarray (k,) uint32
        Used symbols sorted by code length, then symbol.
    first : ndarray (max_len + 1,) int64
        First code of every length.
    offset : ndarray (max_len + 1,) int64
        Rank in ``order`` of the first symbol of every length.
    ends : ndarray (max_len,) int64
        For ``l = 1 .. max_len``, the end of length ``l``'s codes left-aligned
        to ``max_len`` bits; a window below ``ends[l - 1]`` (and not below
        ``ends[l - 2]``) starts with a code of length ``l``.
    max_len : int
    """

    order: np.ndarray
    first: np.ndarray
    offset: np.ndarray
    ends: np.ndarray
    max_len: int

    @classmethod
    def from_lengths(cls, lengths) -> "Canonical":
        lengths = np.asarray(lengths, dtype=np.int64)
        used = np.flatnonzero(lengths)
        order = used[np.lexsort((used, lengths[used]))].astype(np.uint32)
        max_len = int(lengths.max()) if used.size else 0
        count = np.bincount(lengths[used], minlength=max_len + 1)
        count[0] = 0
        first = np.zeros(max_len + 1, dtype=np.int64)
        code = 0
        for length in range(1, max_len + 1):
            code = (code + int(count[length - 1])) << 1
            first[length] = code
        offset = np.concatenate([[0], np.cumsum(count)[:-1]]).astype(np.int64)
        ls = np.arange(1, max_len + 1)
        ends = (first[1:] + count[1:]) << (max_len - ls)
        return cls(order, first, offset, ends.astype(np.int64), max_len)

    def codes(self, alphabet: int) -> np.ndarray:
        """Code of every symbol (0 for unused ones), shape ``(alphabet,)`` uint32."""
        lens = np.zeros(alphabet, dtype=np.int64)
        codes = np.zeros(alphabet, dtype=np.uint32)
        if self.order.size == 0:
            return codes
        rank = np.arange(self.order.size)
        # Length of each sorted symbol: the largest l with offset[l] <= rank
        # (lengths without codes share their successor's offset, so they never win).
        per_len = np.searchsorted(self.offset[1:], rank, side="right")
        lens[self.order] = per_len
        codes[self.order] = (self.first[per_len] + rank - self.offset[per_len]).astype(np.uint32)
        return codes


# ------------------------------------------------------------------ planning and sizes
@dataclass
class StreamPlan:
    """How one index stream is stored, and what each part costs.

    Attributes
    ----------
    count, alphabet : int
        Symbols in the stream; size of the child codebook they index.
    width : int
        Fixed-width bits per index (``index_bits(alphabet)``).
    fixed_bytes : int
        Size of the fixed-width stream.
    lengths : ndarray or None
        Huffman code lengths, ``None`` when Huffman is not applicable (empty stream).
    coded_bits, tree_bytes, sync, sync_bytes : int
        Parts of the Huffman stream.
    tree_mode : int
        :data:`DENSE` or :data:`SPARSE`.
    huffman_bytes : int or None
        Everything the Huffman stream of the indices needs after the mode byte:
        ``FIELD_BYTES + tree_bytes + sync_bytes + ceil(coded_bits / 8)``.
    delta_bytes : int or None
        The same for the Huffman stream of the differences (``None`` when not planned).
    value_code_fits : bool
        The indices' code is under 2^32 bits (its sync offsets are u32), so it may be written.
    mode : int
        The smallest of :data:`FIXED`, :data:`HUFFMAN` and :data:`DELTA` (ties
        in that order).  ``lengths`` ... ``sync_bytes`` describe the code of
        the differences when the mode is :data:`DELTA`, of the indices otherwise.
    """

    count: int
    alphabet: int
    width: int
    fixed_bytes: int
    lengths: np.ndarray | None = None
    coded_bits: int = 0
    tree_mode: int = DENSE
    tree_bytes: int = 0
    sync: int = 1
    sync_bytes: int = 0
    huffman_bytes: int | None = None
    delta_bytes: int | None = None
    mode: int = FIXED
    value_code_fits: bool = True

    @property
    def bytes(self) -> int:
        """Bytes of the chosen representation (the mode byte excluded)."""
        return {FIXED: self.fixed_bytes, HUFFMAN: self.huffman_bytes, DELTA: self.delta_bytes}[self.mode]

    @property
    def hc_bytes(self) -> int:
        """The paper's HC of this stream: the smaller of fixed width and Huffman of the indices."""
        if self.huffman_bytes is not None and self.huffman_bytes < self.fixed_bytes and self.value_code_fits:
            return self.huffman_bytes
        return self.fixed_bytes


def tree_sizes(alphabet: int, n_used: int) -> dict:
    """Bytes of the dense and the sparse serialization of a code over ``alphabet`` symbols."""
    w = index_bits(alphabet)
    return {DENSE: packed_bytes(alphabet, LEN_BITS),
            SPARSE: 4 + packed_bytes(n_used, w) + packed_bytes(n_used, LEN_BITS)}


def sync_for(count: int) -> int:
    """Symbols per sync chunk: at least :data:`MIN_SYNC`, at most :data:`MAX_CHUNKS` chunks."""
    return max(MIN_SYNC, -(-int(count) // MAX_CHUNKS))


def deltas(values, alphabet: int) -> np.ndarray:
    """Differences of consecutive indices modulo ``alphabet`` (the first against 0): what mode 2 codes."""
    v = np.asarray(values, np.int64).ravel()
    return np.diff(v, prepend=0) % int(alphabet)


def undelta(d, alphabet: int) -> np.ndarray:
    """The indices back from :func:`deltas` (uint32, every one below ``alphabet``)."""
    # int64 partial sums cannot overflow: fewer than 2^31 symbols below 2^32 each.
    return (np.cumsum(np.asarray(d, np.int64)) % int(alphabet)).astype(np.uint32)


def _code(p: StreamPlan, symbols: np.ndarray, alphabet: int, max_len: int) -> int:
    """Fill ``p``'s Huffman fields with the code of ``symbols``; return the stream's bytes after the mode byte."""
    freq = np.bincount(symbols, minlength=alphabet)
    p.lengths = code_lengths(freq, max_len)
    p.coded_bits = int(np.dot(freq, p.lengths.astype(np.int64)))
    trees = tree_sizes(alphabet, int(np.count_nonzero(freq)))
    p.tree_mode = DENSE if trees[DENSE] <= trees[SPARSE] else SPARSE
    p.tree_bytes = trees[p.tree_mode]
    p.sync = sync_for(p.count)
    p.sync_bytes = 4 * (-(-p.count // p.sync) - 1)
    return FIELD_BYTES + p.tree_bytes + p.sync_bytes + (p.coded_bits + 7) // 8


def plan(values, alphabet: int, max_len: int = MAX_LEN, delta: bool = True) -> StreamPlan:
    """Size the representations of an index stream and pick the smallest.

    Parameters
    ----------
    values : array_like of int
        The indices, each below ``alphabet``.
    alphabet : int
        Entries of the codebook the indices point into.
    delta : bool
        Also consider the Huffman code of the differences (mode 2); ``False``
        plans only the paper's two (fixed width, Huffman of the indices).
    """
    v = np.asarray(values).ravel()
    count = int(v.size)
    width = index_bits(alphabet)
    p = StreamPlan(count=count, alphabet=int(alphabet), width=width, fixed_bytes=packed_bytes(count, width))
    if count == 0:
        return p
    if int(v.max()) >= alphabet:
        raise ValueError(f"index {int(v.max())} out of range of {alphabet} entries")
    p.huffman_bytes = _code(p, v, alphabet, max_len)
    p.value_code_fits = p.coded_bits < (1 << 32)  # the sync offsets are u32 bit positions
    if p.huffman_bytes < p.fixed_bytes and p.value_code_fits:
        p.mode = HUFFMAN
    if not delta or count < 2:
        return p
    q = StreamPlan(count=count, alphabet=p.alphabet, width=width, fixed_bytes=p.fixed_bytes,
                   huffman_bytes=p.huffman_bytes, value_code_fits=p.value_code_fits)
    q.delta_bytes = _code(q, deltas(v, alphabet), alphabet, max_len)
    if q.delta_bytes < p.bytes and q.coded_bits < (1 << 32):
        q.mode = DELTA
        return q
    p.delta_bytes = q.delta_bytes
    return p


# ------------------------------------------------------------------ encode
def _emit(codes: np.ndarray, lens: np.ndarray) -> bytes:
    """Concatenate variable-length codes (MSB first) into bytes, zero padded."""
    out, carry = [], np.zeros(0, dtype=np.uint8)
    chunk = 1 << 16
    for i in range(0, codes.size, chunk):
        c = codes[i:i + chunk].astype(np.uint64)
        l_ = lens[i:i + chunk].astype(np.uint64)
        aligned = (c << (np.uint64(32) - l_)).astype(">u4")
        bits = np.unpackbits(aligned.view(np.uint8).reshape(-1, 4), axis=1)
        keep = np.arange(32)[None, :] < l_[:, None].astype(np.int64)
        flat = np.concatenate([carry, bits[keep]])
        whole = flat.size - flat.size % 8
        out.append(np.packbits(flat[:whole]).tobytes())
        carry = flat[whole:]
    if carry.size:
        out.append(np.packbits(carry).tobytes())
    return b"".join(out)


def encode_stream(values, alphabet: int, stream_plan: StreamPlan | None = None) -> bytes:
    """Serialize an index stream as planned by :func:`plan` (mode byte first)."""
    v = np.asarray(values).ravel()
    p = stream_plan or plan(v, alphabet)
    if p.mode == FIXED:
        return bytes([FIXED]) + (pack_bits(v, p.width) if p.count else b"")
    if p.mode == DELTA:
        v = deltas(v, alphabet)
    used = np.flatnonzero(p.lengths)
    if p.tree_mode == DENSE:
        tree = pack_bits(p.lengths, LEN_BITS)
    else:
        tree = (struct.pack("<I", used.size) + pack_bits(used, p.width) + pack_bits(p.lengths[used], LEN_BITS))
    can = Canonical.from_lengths(p.lengths)
    codes = can.codes(alphabet)
    lens = p.lengths.astype(np.int64)[v]
    starts = np.concatenate([[0], np.cumsum(lens)])
    sync = starts[p.sync:-1:p.sync] if p.count > p.sync else np.zeros(0, dtype=np.int64)
    coded = _emit(codes[v], lens)
    head = _HUFF_HEAD.pack(can.max_len, p.tree_mode, 0, p.sync, len(tree))
    body = bytes([p.mode]) + head + tree + sync.astype("<u4").tobytes() + coded
    assert len(body) == 1 + p.bytes, (len(body), p.bytes)
    return body


# ------------------------------------------------------------------ decode
def _fail(path, field, expected, found):
    raise BTFFormatError(path, field, expected, found)


def _read_tree(buf: bytes, tree_mode: int, alphabet: int, max_len: int, path, field) -> np.ndarray:
    w = index_bits(alphabet)
    if tree_mode == DENSE:
        need = packed_bytes(alphabet, LEN_BITS)
        if len(buf) != need:
            _fail(path, f"{field}.tree", f"{need} bytes (dense, {alphabet} symbols)", f"{len(buf)} bytes")
        lengths = unpack_bits(buf, alphabet, LEN_BITS).astype(np.uint8)
    elif tree_mode == SPARSE:
        if len(buf) < 4:
            _fail(path, f"{field}.tree", "at least 4 bytes (sparse)", f"{len(buf)} bytes")
        (k,) = struct.unpack_from("<I", buf)
        if k > alphabet:
            _fail(path, f"{field}.tree", f"at most {alphabet} used symbols", str(k))
        need = 4 + packed_bytes(k, w) + packed_bytes(k, LEN_BITS)
        if len(buf) != need:
            _fail(path, f"{field}.tree", f"{need} bytes (sparse, {k} symbols)", f"{len(buf)} bytes")
        syms = unpack_bits(buf[4:], k, w)
        lens = unpack_bits(buf[4 + packed_bytes(k, w):], k, LEN_BITS)
        if k and (np.any(np.diff(syms.astype(np.int64)) <= 0) or int(syms[-1]) >= alphabet):
            _fail(path, f"{field}.tree", f"ascending symbols below {alphabet}", "unsorted or out of range")
        if k and int(lens.min()) == 0:
            _fail(path, f"{field}.tree", "non-zero code lengths", "a zero length")
        lengths = np.zeros(alphabet, dtype=np.uint8)
        lengths[syms] = lens
    else:
        _fail(path, f"{field}.tree_mode", "0 (dense) or 1 (sparse)", str(tree_mode))
    if lengths.size and int(lengths.max()) != max_len:
        _fail(path, f"{field}.tree", f"longest code {max_len} as in max_len", f"longest {int(lengths.max())}")
    if not np.any(lengths):
        _fail(path, f"{field}.tree", "at least one used symbol", "none")
    if not kraft_ok(lengths):
        _fail(path, f"{field}.tree", "code lengths satisfying Kraft's inequality", "an impossible code")
    return lengths


#: Streams of at most this many sync chunks are decoded symbol by symbol in plain Python:
#: below a few thousand symbols that beats one numpy step (a dozen small temporaries) per symbol.
_PY_CHUNKS = 4


def _decode_python(coded: bytes, starts, count, sync, can: Canonical, total_bits, path, field, out) -> np.ndarray:
    """Decode ``count`` symbols chunk by chunk with integer arithmetic; return each chunk's end bit."""
    from bisect import bisect_right

    L = can.max_len
    data = coded + b"\0\0\0\0"
    ends = can.ends.tolist()
    offset, first, order = can.offset.tolist(), can.first.tolist(), can.order.tolist()
    frm = int.from_bytes
    ends_at = []
    i = 0
    for c, start in enumerate(starts.tolist()):
        p = start
        for _ in range(min(sync, count - i)):
            b = p >> 3
            win = ((frm(data[b:b + 4], "big") << (p & 7)) & 0xFFFFFFFF) >> (32 - L)
            li = bisect_right(ends, win)
            if li >= L:
                _fail(path, field, "valid Huffman codes", f"an unassigned code near bit {p}")
            ln = li + 1
            out[i] = order[offset[ln] + (win >> (L - ln)) - first[ln]]
            p += ln
            if p > total_bits:
                _fail(path, field, f"codes within {total_bits} coded bits", "a code running past the end")
            i += 1
        ends_at.append(p)
    return np.asarray(ends_at, dtype=np.int64)


def decode_stream(buf, count: int, alphabet: int, path=None, field: str = "stream") -> np.ndarray:
    """Read an index stream written by :func:`encode_stream`.

    Parameters
    ----------
    buf : bytes-like
        Exactly the stream's payload.
    count, alphabet : int
        Symbols expected and the child codebook's size, from the file header.
    path, field
        Named in errors.

    Returns
    -------
    ndarray (count,) uint32
        Every value is below ``alphabet`` (guaranteed by the tree, and by the
        modulo for differences).

    Raises
    ------
    BTFFormatError
        Any size, mode, tree or code that does not fit; nothing is allocated
        before its size has been checked against ``len(buf)``.
    """
    buf = memoryview(buf).cast("B")
    if len(buf) < 1:
        _fail(path, field, "a mode byte", "0 bytes")
    mode = buf[0]
    if count > 0 and alphabet == 0:
        _fail(path, field, "an empty stream (its codebook has no entries)", f"{count} indices")
    if mode == FIXED:
        width = index_bits(alphabet)
        need = 1 + packed_bytes(count, width)
        if len(buf) != need:
            _fail(path, field, f"{need} bytes ({count} indices at {width} bits)", f"{len(buf)} bytes")
        v = unpack_bits(buf[1:], count, width)
        if count and int(v.max()) >= alphabet:
            bad = int(np.argmax(v >= alphabet))
            _fail(path, field, f"indices below {alphabet}", f"index {int(v[bad])} at position {bad}")
        return v
    if mode not in (HUFFMAN, DELTA):
        _fail(path, f"{field}.mode", "0 (fixed width), 1 (Huffman) or 2 (Huffman of differences)", str(mode))
    if count == 0:
        _fail(path, f"{field}.mode", "0 (fixed width) for an empty stream", f"{mode} ({MODE_NAMES[mode]})")
    out = _decode_huffman(buf, count, alphabet, path, field)
    return undelta(out, alphabet) if mode == DELTA else out


def _decode_huffman(buf, count: int, alphabet: int, path, field) -> np.ndarray:
    """The symbols of a mode-1 or mode-2 payload (``buf`` from its mode byte on), every field checked."""
    if len(buf) < 1 + FIELD_BYTES:
        _fail(path, field, f"at least {1 + FIELD_BYTES} bytes (Huffman fields)", f"{len(buf)} bytes")
    max_len, tree_mode, reserved, sync, tree_bytes = _HUFF_HEAD.unpack_from(buf, 1)
    if not 1 <= max_len <= MAX_LEN:
        _fail(path, f"{field}.max_len", f"1 .. {MAX_LEN}", str(max_len))
    if reserved != 0:
        _fail(path, f"{field}.reserved", "0", str(reserved))
    # The writer's chunking is a function of the count alone; holding the file to it
    # bounds both the output allocation and the decoding loop (one step per chunk symbol).
    if sync != sync_for(count):
        _fail(path, f"{field}.sync", f"{sync_for(count)} symbols per chunk for {count} symbols", str(sync))
    n_chunks = -(-count // sync)
    pos0 = 1 + FIELD_BYTES
    if tree_bytes > len(buf) - pos0 - 4 * (n_chunks - 1):
        _fail(path, f"{field}.tree_bytes", f"at most {len(buf) - pos0 - 4 * (n_chunks - 1)}", str(tree_bytes))
    coded_at = pos0 + tree_bytes + 4 * (n_chunks - 1)
    coded_bytes = len(buf) - coded_at
    # Every symbol takes at least one bit: a count the coded bytes cannot hold is corrupt.
    if count > 8 * coded_bytes:
        _fail(path, field, f"at least {packed_bytes(count, 1)} coded bytes for {count} symbols", f"{coded_bytes}")
    if tree_mode == DENSE and packed_bytes(alphabet, LEN_BITS) != tree_bytes:
        _fail(path, f"{field}.tree", f"{packed_bytes(alphabet, LEN_BITS)} bytes (dense, {alphabet} symbols)",
              f"{tree_bytes} bytes")
    lengths = _read_tree(bytes(buf[pos0:pos0 + tree_bytes]), tree_mode, alphabet, max_len, path, field)
    offsets = np.frombuffer(buf[pos0 + tree_bytes:coded_at], dtype="<u4").astype(np.int64)
    total_bits = 8 * coded_bytes
    starts = np.concatenate([[0], offsets])
    if np.any(np.diff(starts) < sync) or (starts.size and int(starts[-1]) > total_bits):
        _fail(path, f"{field}.sync", f"chunk offsets increasing by at least {sync} bits, within {total_bits}",
              "offsets out of order or range")
    can = Canonical.from_lengths(lengths)
    if n_chunks <= _PY_CHUNKS:
        out = np.empty(count, dtype=np.uint32)
        pos_end = _decode_python(bytes(buf[coded_at:]), starts, count, sync, can, total_bits, path, field, out)
        if n_chunks > 1 and np.any(pos_end[:-1] != starts[1:]):
            _fail(path, f"{field}.sync", "chunks ending where the next one starts", "a mismatch")
        if (int(pos_end[-1]) + 7) // 8 != coded_bytes:
            _fail(path, field, f"{(int(pos_end[-1]) + 7) // 8} coded bytes", f"{coded_bytes} bytes")
        return out
    L = can.max_len
    data = np.zeros(coded_bytes + 4, dtype=np.uint32)
    data[:coded_bytes] = np.frombuffer(buf[coded_at:], dtype=np.uint8)
    out = np.empty((n_chunks, sync), dtype=np.uint32)
    last = count - (n_chunks - 1) * sync
    pos = starts.copy()
    order = can.order.astype(np.int64)
    for s in range(sync):
        rows = slice(None) if s < last else slice(0, n_chunks - 1)
        p = pos[rows]
        if p.size == 0:
            break
        b = p >> 3
        word = (data[b] << 24) | (data[b + 1] << 16) | (data[b + 2] << 8) | data[b + 3]
        win = ((word.astype(np.int64) << (p & 7)) & 0xFFFFFFFF) >> (32 - L)
        li = np.searchsorted(can.ends, win, side="right")
        if int(li.max()) >= L:
            _fail(path, field, "valid Huffman codes", f"an unassigned code near bit {int(p[np.argmax(li >= L)])}")
        ln = li + 1
        out[rows, s] = order[can.offset[ln] + (win >> (L - ln)) - can.first[ln]]
        p = p + ln
        if int(p.max()) > total_bits:
            _fail(path, field, f"codes within {total_bits} coded bits", "a code running past the end")
        pos[rows] = p
    if n_chunks > 1 and np.any(pos[:-1] != starts[1:]):
        _fail(path, f"{field}.sync", "chunks ending where the next one starts", "a mismatch")
    if (int(pos[-1]) + 7) // 8 != coded_bytes:
        _fail(path, field, f"{(int(pos[-1]) + 7) // 8} coded bytes", f"{coded_bytes} bytes")
    return out.ravel()[:count]
