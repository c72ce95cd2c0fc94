"""The compiled half of stream mode 3 (:mod:`btfcore.context_coding`): its token model and range coder (numba).

:func:`encode_stream` and :func:`decode_stream` walk a stream once, each computing the same
integer frequencies from what it has coded so far, and code every symbol with a byte-wise
range coder with carry propagation (the scheme of LZMA's: 32-bit range, 33-bit low, a
cached byte and a count of pending 0xFF bytes; totals at most 2**16).  Imported only to
code or decode a mode-3 stream, so reading other files never loads numba.
"""
from __future__ import annotations

import numba
import numpy as np

from .context_coding import (BIT_TOTAL, JUMP, LEFT, N_CONTEXTS, N_TOKENS, NEW, NEXT, OLD, SIB, TOKEN_TOTAL,
                             UNIFORM_MAX, UP, _NONE)

# ---------------------------------------------------------------------------------------------- the range coder
# Symbols are given as integer (cumulative, frequency, total); encoder and decoder share the model functions
# below, so both see the same frequencies.
_TOP = 1 << 24
_MASK32 = (1 << 32) - 1


@numba.njit(nogil=True, cache=True)
def _put(buf, n, byte):
    """Append ``byte`` to ``buf`` (``n`` used), growing it; returns the buffer (a new one when grown)."""
    if n >= len(buf):
        bigger = np.zeros(2 * len(buf) + 64, np.uint8)
        bigger[: len(buf)] = buf
        buf = bigger
    buf[n] = byte
    return buf


@numba.njit(nogil=True, cache=True)
def _shift_low(st, buf):
    """LZMA's ShiftLow: settle the cached byte (and pending 0xFF bytes) once no carry can reach them."""
    low = st[0]
    if (low & _MASK32) < 0xFF000000 or (low >> 32) != 0:
        carry = low >> 32
        temp = st[2]
        while True:
            buf = _put(buf, st[4], (temp + carry) & 0xFF)
            st[4] += 1
            temp = 0xFF
            st[3] -= 1
            if st[3] == 0:
                break
        st[2] = (low >> 24) & 0xFF
    st[3] += 1
    st[0] = (low & 0x00FFFFFF) << 8
    return buf


@numba.njit(nogil=True, cache=True)
def _enc(st, buf, cum, freq, total):
    """Code the symbol ``[cum, cum + freq)`` of ``total``."""
    r = st[1] // total
    st[0] += r * cum
    st[1] = r * freq
    while st[1] < _TOP:
        st[1] = (st[1] << 8) & _MASK32
        buf = _shift_low(st, buf)
    return buf


@numba.njit(nogil=True, cache=True)
def _next_byte(dt, code):
    """The next byte of the code (0 past its end, counted in ``dt[3]``: the reader then refuses the stream)."""
    p = dt[2]
    dt[2] = p + 1
    if p < len(code):
        return np.int64(code[p])
    dt[3] += 1
    return np.int64(0)


@numba.njit(nogil=True, cache=True)
def _dec_start(dt, code):
    """Start decoding: the first byte (always 0) and four more into the code value."""
    dt[0] = 0
    dt[1] = _MASK32
    for _ in range(5):
        dt[0] = ((dt[0] << 8) | _next_byte(dt, code)) & _MASK32


@numba.njit(nogil=True, cache=True)
def _dec_target(dt, total):
    """The value in ``[0, total)`` the next symbol's range holds (``total`` or more: a corrupt code)."""
    r = dt[1] // total
    dt[4] = r
    return dt[0] // r


@numba.njit(nogil=True, cache=True)
def _dec_take(dt, code, cum, freq):
    """Consume the symbol ``[cum, cum + freq)`` found by :func:`_dec_target`."""
    r = dt[4]
    dt[0] -= r * cum
    dt[1] = r * freq
    while dt[1] < _TOP:
        dt[0] = ((dt[0] << 8) | _next_byte(dt, code)) & _MASK32
        dt[1] = (dt[1] << 8) & _MASK32


# ---------------------------------------------------------------------------------------------- the token model
@numba.njit(nogil=True, cache=True)
def _state(x, tokens, sib, d, i):
    """``(L, U, S, context)`` at flat position ``i`` (-1 for a missing prediction)."""
    r = i // d
    j = i - r * d
    L = np.int64(x[i - 1]) if j > 0 else np.int64(-1)
    U = np.int64(x[i - d]) if r > 0 else np.int64(-1)
    s = np.int64(sib[r]) if len(sib) else np.int64(-1)
    S = np.int64(x[s * d + j]) if s >= 0 else np.int64(-1)
    cl = np.int64(tokens[i - 1]) if j > 0 else np.int64(_NONE)
    cu = np.int64(tokens[i - d]) if r > 0 else np.int64(_NONE)
    return L, U, S, (cl * (N_TOKENS + 1) + cu) * 2 + (1 if S >= 0 else 0)


@numba.njit(nogil=True, cache=True)
def _valid(valid, L, U, S, hi, a):
    n = L + 1
    valid[LEFT] = L >= 0
    valid[UP] = U >= 0 and U != L
    valid[SIB] = S >= 0 and S != L and S != U
    valid[NEXT] = L >= 0 and n <= hi and n != U and n != S
    valid[NEW] = hi + 1 < a
    valid[OLD] = hi >= 0
    valid[JUMP] = hi + 2 < a


@numba.njit(nogil=True, cache=True)
def _freqs(counts, ctx, valid, f):
    """The tokens' frequencies in context ``ctx``: ``4 count + 1`` where possible (the prior 1/4), else 0; total."""
    tot = 0
    for t in range(N_TOKENS):
        f[t] = 4 * counts[ctx, t] + 1 if valid[t] else 0
        tot += f[t]
    return tot


@numba.njit(nogil=True, cache=True)
def _count(counts, ctx, t):
    """Count token ``t`` in ``ctx``, halving the context's counts once their frequencies could pass 2**16."""
    counts[ctx, t] += 1
    tot = 0
    for u in range(N_TOKENS):
        tot += 4 * counts[ctx, u] + 1
    if tot > TOKEN_TOTAL:
        for u in range(N_TOKENS):
            counts[ctx, u] >>= 1


@numba.njit(nogil=True, cache=True)
def _bit_freq(n0, n1, node):
    """Frequency of a 1 at tree ``node`` out of :data:`BIT_TOTAL`: ``(n1 + 1/2) / (n0 + n1 + 1)`` of it, kept in
    ``[1, BIT_TOTAL)``."""
    f1 = ((2 * np.int64(n1[node]) + 1) * BIT_TOTAL) // (2 * (np.int64(n0[node]) + np.int64(n1[node])) + 2)
    return min(max(f1, 1), BIT_TOTAL - 1)


@numba.njit(nogil=True, cache=True)
def _learn(n0, n1, v, width, low):
    """Count ``v``'s top bits along its path in the tree."""
    node = 1
    for k in range(width - 1, low - 1, -1):
        if (v >> k) & 1:
            n1[node] += 1
            node = 2 * node + 1
        else:
            n0[node] += 1
            node = 2 * node


@numba.njit(nogil=True, cache=True)
def _enc_uniform(st, buf, value, size):
    """``value`` in ``[0, size)``: one symbol, or a high part and a 16-bit low part where ``size`` exceeds 2**16."""
    if size <= UNIFORM_MAX:
        if size > 1:
            buf = _enc(st, buf, value, 1, size)
        return buf
    hi_size = -(-size // UNIFORM_MAX)
    buf = _enc(st, buf, value // UNIFORM_MAX, 1, hi_size)
    return _enc(st, buf, value % UNIFORM_MAX, 1, UNIFORM_MAX)


@numba.njit(nogil=True, cache=True)
def _dec_uniform(dt, code, size):
    """:func:`_enc_uniform` read back (may return ``size`` or more from a corrupt code)."""
    if size <= 1:
        return np.int64(0)
    if size <= UNIFORM_MAX:
        v = _dec_target(dt, size)
        if v >= size:
            return size
        _dec_take(dt, code, v, 1)
        return v
    hi_size = -(-size // UNIFORM_MAX)
    h = _dec_target(dt, hi_size)
    if h >= hi_size:
        return size
    _dec_take(dt, code, h, 1)
    lo = _dec_target(dt, UNIFORM_MAX)
    if lo >= UNIFORM_MAX:
        return size
    _dec_take(dt, code, lo, 1)
    return h * UNIFORM_MAX + lo


@numba.njit(nogil=True, cache=True)
def _model(count, depth):
    """The adaptive state both directions start from: token counts per context, the bit tree's counts of 0s and
    1s, the tokens so far, and two scratch rows (possible tokens, their frequencies)."""
    return (np.zeros((N_CONTEXTS, N_TOKENS), np.int64), np.zeros(2 << depth, np.uint32),
            np.zeros(2 << depth, np.uint32), np.zeros(count, np.int8), np.zeros(N_TOKENS, np.bool_),
            np.zeros(N_TOKENS, np.int64))


@numba.njit(nogil=True, cache=True)
def _update(counts, n0, n1, tokens, i, ctx, t, v, hi, width, low):
    """Learn index ``v`` (token ``t`` in ``ctx``) at position ``i``; the largest index so far."""
    tokens[i] = t
    _count(counts, ctx, t)
    _learn(n0, n1, v, width, low)
    return max(hi, v)


@numba.njit(nogil=True, cache=True)
def encode_stream(x, alphabet, d, sib, width, depth):
    """The range code of stream ``x`` (the bytes, before the padding to words)."""
    low = width - depth
    count = len(x)
    counts, n0, n1, tokens, valid, f = _model(count, depth)
    st = np.zeros(5, np.int64)  # low, range, cache, cache size, bytes out
    st[1] = _MASK32
    st[3] = 1
    buf = np.zeros(max(64, count // 4), np.uint8)
    hi = np.int64(-1)
    for i in range(count):
        v = np.int64(x[i])
        L, U, S, ctx = _state(x, tokens, sib, d, i)
        _valid(valid, L, U, S, hi, alphabet)
        t = _token(v, L, U, S, hi, valid)
        tot = _freqs(counts, ctx, valid, f)
        cum = 0
        for u in range(t):
            cum += f[u]
        buf = _enc(st, buf, cum, f[t], tot)
        if t == OLD:
            node = 1
            lo = np.int64(0)
            for k in range(width - 1, low - 1, -1):
                bit = (v >> k) & 1
                if lo + (np.int64(1) << k) <= hi:  # else the bit is 0: a 1 would lead above the largest index
                    f1 = _bit_freq(n0, n1, node)
                    if bit:
                        buf = _enc(st, buf, BIT_TOTAL - f1, f1, BIT_TOTAL)
                    else:
                        buf = _enc(st, buf, 0, BIT_TOTAL - f1, BIT_TOTAL)
                lo += bit << k
                node = 2 * node + bit
            if low:
                buf = _enc_uniform(st, buf, v - lo, min(hi - lo + 1, np.int64(1) << low))
        elif t == JUMP:
            buf = _enc_uniform(st, buf, v - hi - 2, alphabet - hi - 2)
        hi = _update(counts, n0, n1, tokens, i, ctx, t, v, hi, width, low)
    for _ in range(5):
        buf = _shift_low(st, buf)
    return buf[: st[4]]


@numba.njit(nogil=True, cache=True)
def decode_stream(code, count, alphabet, d, sib, width, depth, x):
    """Decode ``count`` indices into ``x``; returns ``(status, position, bytes read, bytes past the end)``:
    status 0 (decoded), 1 (a symbol outside its range: a corrupt code), 2 (an index beyond the alphabet or above
    the largest so far)."""
    low = width - depth
    counts, n0, n1, tokens, valid, f = _model(count, depth)
    dt = np.zeros(5, np.int64)  # code value, range, bytes read, bytes past the end, r of the symbol
    _dec_start(dt, code)
    hi = np.int64(-1)
    for i in range(count):
        L, U, S, ctx = _state(x, tokens, sib, d, i)
        _valid(valid, L, U, S, hi, alphabet)
        tot = _freqs(counts, ctx, valid, f)
        target = _dec_target(dt, tot)
        if target >= tot:
            return 1, i, dt[2], dt[3]
        t = 0
        cum = 0
        while cum + f[t] <= target:
            cum += f[t]
            t += 1
        _dec_take(dt, code, cum, f[t])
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
            node = 1
            v = np.int64(0)
            for k in range(width - 1, low - 1, -1):
                bit = 0
                if v + (np.int64(1) << k) <= hi:
                    f1 = _bit_freq(n0, n1, node)
                    b = _dec_target(dt, BIT_TOTAL)
                    if b >= BIT_TOTAL:
                        return 1, i, dt[2], dt[3]
                    if b >= BIT_TOTAL - f1:
                        bit = 1
                        _dec_take(dt, code, BIT_TOTAL - f1, f1)
                    else:
                        _dec_take(dt, code, 0, BIT_TOTAL - f1)
                v += bit << k
                node = 2 * node + bit
            if low:
                size = min(hi - v + 1, np.int64(1) << low)
                w = _dec_uniform(dt, code, size)
                if w >= size:
                    return 2, i, dt[2], dt[3]
                v += w
        else:
            size = alphabet - hi - 2
            w = _dec_uniform(dt, code, size)
            if w >= size:
                return 2, i, dt[2], dt[3]
            v = hi + 2 + w
        x[i] = v
        hi = _update(counts, n0, n1, tokens, i, ctx, t, v, hi, width, low)
    return 0, count, dt[2], dt[3]


@numba.njit(nogil=True, cache=True)
def count_tokens(x, alphabet, d, sib, out):
    """Count the tokens of stream ``x`` into ``out`` (the bit counts do not decide tokens)."""
    tokens = np.zeros(len(x), np.int8)
    valid = np.zeros(N_TOKENS, np.bool_)
    hi = np.int64(-1)
    for i in range(len(x)):
        v = np.int64(x[i])
        L, U, S, _ = _state(x, tokens, sib, d, i)
        _valid(valid, L, U, S, hi, alphabet)
        t = _token(v, L, U, S, hi, valid)
        tokens[i] = t
        out[t] += 1
        if v > hi:
            hi = v


@numba.njit(nogil=True, cache=True)
def _token(v, L, U, S, hi, valid):
    """The token of index ``v`` (the first prediction it equals, in the order of the table)."""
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
