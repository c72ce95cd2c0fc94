"""Huffman coding of index streams: lossless, optimal, canonical, prefix-free, and the plan picks the smaller."""
from __future__ import annotations

import heapq

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from btfcore import huffman as hc
from btfcore.errors import BTFFormatError
from btfcore.quantize import index_bits

FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _heap_huffman_cost(freq) -> int:
    """Total coded bits of an optimal (unlimited) Huffman code: the textbook heap merge, a second implementation."""
    f = [int(x) for x in freq if x > 0]
    if len(f) == 1:
        return f[0]  # one symbol still costs one bit per occurrence
    heapq.heapify(f)
    cost = 0
    while len(f) > 1:
        a, b = heapq.heappop(f), heapq.heappop(f)
        cost += a + b
        heapq.heappush(f, a + b)
    return cost


@st.composite
def streams(draw):
    kind = draw(st.sampled_from(["uniform", "single", "skewed", "large", "runs"]))
    seed = draw(st.integers(0, 2 ** 32 - 1))
    rng = np.random.default_rng(seed)
    if kind == "single":
        alphabet = draw(st.integers(1, 300))
        count = draw(st.integers(1, 5000))
        v = np.full(count, draw(st.integers(0, alphabet - 1)))
    elif kind == "uniform":
        alphabet = draw(st.integers(1, 64))
        count = draw(st.integers(0, 3000))
        v = rng.integers(0, alphabet, count)
    elif kind == "skewed":
        alphabet = draw(st.integers(2, 5000))
        count = draw(st.integers(1, 20000))
        v = np.minimum(rng.geometric(draw(st.floats(0.05, 0.95)), count) - 1, alphabet - 1)
    elif kind == "large":
        alphabet = draw(st.integers(2 ** 16, 2 ** 20))
        count = draw(st.integers(1, 3000))
        v = (rng.zipf(1.3, count) - 1) % alphabet
    else:  # what the encoder writes above: new entries in a row, now and then a jump back (wrapping round)
        alphabet = draw(st.integers(2, 2 ** 20))
        count = draw(st.integers(1, 5000))
        steps = np.where(rng.random(count) < draw(st.floats(0.0, 0.5)), rng.integers(0, alphabet, count), 1)
        v = (rng.integers(0, alphabet) + np.cumsum(steps)) % alphabet
    return v.astype(np.uint32), alphabet


@FAST
@given(streams())
def test01_lossless(stream):
    v, alphabet = stream
    data = hc.encode_stream(v, alphabet)
    p = hc.plan(v, alphabet)
    assert len(data) == 1 + p.bytes
    np.testing.assert_array_equal(hc.decode_stream(data, v.size, alphabet), v)


@FAST
@given(streams())
def test02_plan_picks_smaller(stream):
    v, alphabet = stream
    p = hc.plan(v, alphabet)
    fixed = hc.packed_bytes(v.size, index_bits(alphabet))
    assert p.fixed_bytes == fixed
    if v.size:
        # the Huffman size is what encode_stream really writes in Huffman mode
        forced = hc.plan(v, alphabet, delta=False)
        forced.mode = hc.HUFFMAN
        assert len(hc.encode_stream(v, alphabet, forced)) == 1 + forced.huffman_bytes
        assert p.huffman_bytes == forced.huffman_bytes and p.hc_bytes == min(fixed, p.huffman_bytes)
        # the paper's two modes alone, then the differences as a third
        paper = hc.plan(v, alphabet, delta=False)
        assert paper.bytes == p.hc_bytes and paper.mode == (hc.HUFFMAN if p.huffman_bytes < fixed else hc.FIXED)
        if v.size > 1:
            # the differences' size is that of an ordinary Huffman stream of the differences
            d = hc.deltas(v, alphabet)
            assert np.all(d < alphabet) and np.array_equal(hc.undelta(d, alphabet), v)
            assert p.delta_bytes == hc.plan(d, alphabet, delta=False).huffman_bytes
            assert p.bytes == min(p.hc_bytes, p.delta_bytes)
            assert p.mode == (hc.DELTA if p.delta_bytes < p.hc_bytes else paper.mode)
    # a forced fixed-width stream decodes too
    forced = hc.plan(v, alphabet)
    forced.mode = hc.FIXED
    np.testing.assert_array_equal(hc.decode_stream(hc.encode_stream(v, alphabet, forced), v.size, alphabet), v)


@FAST
@given(st.lists(st.integers(0, 10 ** 6), min_size=1, max_size=400))
def test03_lengths_optimal_and_kraft(freq):
    freq = np.array(freq)
    if not freq.any():
        freq[0] = 1
    lengths = hc.code_lengths(freq)
    assert hc.kraft_ok(lengths)
    assert np.all((lengths > 0) == (freq > 0))
    if np.count_nonzero(freq) > 1:
        # a complete code: the Kraft sum is exactly one
        used = lengths[lengths > 0].astype(np.int64)
        assert int(np.sum(np.left_shift(1, 40 - used))) == 1 << 40
    if lengths.max() < hc.MAX_LEN:  # not length-limited: optimal, as the heap merge says
        assert int(np.dot(freq, lengths)) == _heap_huffman_cost(freq)


@pytest.mark.parametrize("max_len", [5, 8, 12])
def test04_length_limit(max_len):
    fib = [1, 1]
    while len(fib) < 30:
        fib.append(fib[-1] + fib[-2])   # Fibonacci weights force a code of depth 29
    freq = np.array(fib)
    lengths = hc.code_lengths(freq, max_len=max_len)
    assert lengths.max() == max_len and hc.kraft_ok(lengths)
    assert int(np.dot(freq, lengths)) >= _heap_huffman_cost(freq)   # never beats the optimum
    used = lengths.astype(np.int64)
    assert int(np.sum(np.left_shift(1, max_len - used))) == 1 << max_len   # still complete


def test05_long_codes_round_trip():
    # Fibonacci-distributed stream: its optimal code is 25 deep, limited to 24 bits, encoded and decoded
    fib = [1, 1]
    while len(fib) < 26:
        fib.append(fib[-1] + fib[-2])
    fib = np.array(fib)
    v = np.repeat(np.arange(fib.size), fib).astype(np.uint32)
    np.random.default_rng(0).shuffle(v)
    p = hc.plan(v, 40)
    assert p.lengths.max() == hc.MAX_LEN and p.mode == hc.HUFFMAN
    np.testing.assert_array_equal(hc.decode_stream(hc.encode_stream(v, 40), v.size, 40), v)


@FAST
@given(st.lists(st.integers(0, 12), min_size=2, max_size=40).filter(lambda x: sum(1 for i in x if i) >= 2))
def test06_canonical_prefix_free(lens):
    lengths = np.array(lens)
    if not hc.kraft_ok(lengths):
        return
    can = hc.Canonical.from_lengths(lengths)
    codes = can.codes(lengths.size)
    words = [format(int(codes[s]), f"0{lengths[s]}b") for s in range(lengths.size) if lengths[s]]
    assert all(len(w) == int(lengths[s]) for w, s in zip(words, np.flatnonzero(lengths)))
    for i, a in enumerate(words):
        for j, b in enumerate(words):
            assert i == j or not b.startswith(a)
    # canonical: ordered by (length, symbol), codes are consecutive integers within a length
    order = sorted(np.flatnonzero(lengths), key=lambda s: (lengths[s], s))
    vals = [int(codes[s]) << (can.max_len - lengths[s]) for s in order]
    assert vals == sorted(vals)


@FAST
@given(st.integers(1, 32), st.integers(0, 2000), st.integers(0, 2 ** 32 - 1))
def test07_pack_bits(width, count, seed):
    v = np.random.default_rng(seed).integers(0, 1 << width, count, dtype=np.uint64).astype(np.uint32)
    buf = hc.pack_bits(v, width)
    assert len(buf) == hc.packed_bytes(count, width)
    np.testing.assert_array_equal(hc.unpack_bits(buf, count, width), v)


def test11_differences_code_runs_of_new_entries():
    """A stream of mostly consecutive indices (an upper codebook's children): mode 2, a bit or two per index."""
    rng = np.random.default_rng(4)
    alphabet = 300_000
    steps = np.where(rng.random(200_000) < 0.05, rng.integers(0, alphabet, 200_000), 1)
    v = (np.cumsum(steps) % alphabet).astype(np.uint32)
    p = hc.plan(v, alphabet)
    assert p.mode == hc.DELTA and p.bytes < p.hc_bytes / 4 and p.hc_bytes == p.fixed_bytes
    data = hc.encode_stream(v, alphabet)
    assert data[0] == hc.DELTA and len(data) == 1 + p.bytes
    np.testing.assert_array_equal(hc.decode_stream(data, v.size, alphabet), v)
    # a damaged one is refused like any Huffman stream
    with pytest.raises(BTFFormatError, match="d.mlvq"):
        hc.decode_stream(data[:-3], v.size, alphabet, path="d.mlvq")


def test08_sync_chunks_span_large_streams():
    rng = np.random.default_rng(3)
    v = np.minimum(rng.geometric(0.2, 300_000) - 1, 999).astype(np.uint32)
    p = hc.plan(v, 1000)
    assert p.sync == hc.sync_for(v.size) and p.sync_bytes == 4 * (-(-v.size // p.sync) - 1)
    np.testing.assert_array_equal(hc.decode_stream(hc.encode_stream(v, 1000), v.size, 1000), v)


def test09_corrupt_streams_refused():
    v = np.minimum(np.random.default_rng(1).geometric(0.3, 5000) - 1, 99).astype(np.uint32)
    data = bytearray(hc.encode_stream(v, 100))
    assert data[0] == hc.HUFFMAN
    cases = {
        "mode": bytes([7]) + bytes(data[1:]),
        "sync": bytes(data[:5]) + (12345).to_bytes(4, "little") + bytes(data[9:]),
        "truncated": bytes(data[:-2]),
        "count": None,
    }
    for name, blob in cases.items():
        with pytest.raises(BTFFormatError, match="f.mlvq"):
            if name == "count":
                hc.decode_stream(bytes(data), v.size + 100, 100, path="f.mlvq")
            else:
                hc.decode_stream(blob, v.size, 100, path="f.mlvq")


_BIG = np.minimum(np.random.default_rng(9).geometric(0.15, 12_000) - 1, 299).astype(np.uint32)
_BIG_DATA = hc.encode_stream(_BIG, 300)


@settings(max_examples=150, deadline=2000, derandomize=True)
@given(st.lists(st.tuples(st.integers(0, 10 ** 9), st.integers(1, 255)), min_size=1, max_size=6),
       st.integers(0, 10 ** 9), st.booleans())
def test10_fuzz_chunked_decoder(flips, cut, truncate):
    """Damaged multi-chunk streams (the vectorized numpy path): a valid stream or BTFFormatError, nothing else."""
    assert _BIG_DATA[0] == hc.HUFFMAN and -(-_BIG.size // hc.sync_for(_BIG.size)) > 4
    blob = bytearray(_BIG_DATA)
    for pos, x in flips:
        blob[pos % len(blob)] ^= x
    if truncate:
        blob = blob[:cut % len(blob)]
    try:
        v = hc.decode_stream(bytes(blob), _BIG.size, 300, path="s.mlvq")
    except BTFFormatError as e:
        assert "s.mlvq" in str(e)
        return
    assert v.shape == _BIG.shape and int(v.max()) < 300
