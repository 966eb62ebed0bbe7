"""Decimal text <-> float64 for whole arrays at once, bit for bit as Python's ``float()``/``repr()``.

The AMC reader and writer move hundreds of thousands of numbers per clip; one Python
call per number (~1 us here) would cost more than everything else. These functions
work on bytes with numpy, a few dozen array operations per call whatever the count:

- :func:`parse_decimals` reads tokens given as ``(start, length)`` into a byte buffer
  (:func:`parse_decimals_ending`: given by their ends, or one separator apart, with no
  array the size of the tokens made but the results). A token that is a plain decimal
  (``[+-]digits[.digits][e[+-]digits]``) gets exactly ``float(token)``; anything else
  (``inf``, ``1_000``, Unicode digits, garbage) is flagged for the caller, whose slower
  parser then decides what it means. Tokens of at most 8 bytes ``[-]digits[.digits]``
  are read from the one word that ends where they end (most of a capture), a sign and 8
  bytes (``-0.395121``), the other short shapes and C's ``3.64024e-015`` (such a
  mantissa, a short exponent) from word readers; the rest by a general reader of three
  words.
- :func:`shortest_pieces` writes each value as ``repr(value)`` would: the shortest digits
  that read back to the same float64 (nearest of them, ties to even), ``1e-05`` /
  ``0.0001`` / ``123.0`` layout; :func:`shortest_texts` / :func:`shortest_lines` the same
  texts back to back (with separators: whole frame lines). Decimals of at most 8 fraction
  and 15 digits in all (most values read from a file) take a short path of their own.
  :func:`shortest_lines` writes every text as little-endian words that start where it
  starts (decimals below 1e4 from tables of 4-digit groups) and stores the words at the
  texts' offsets, each completed with the next text's first bytes so that overlapping
  stores agree: no byte-level gather.
- :func:`gather_ranges` concatenates byte ranges of a buffer, the glue both use to
  build whole files without Python strings per value; :func:`splice` replaces some
  token ranges of a text (the writers' changed values) through it.
- :func:`preimage` finds the float64 a writer puts in a file so that the reader's
  conversion (degrees to radians, OFFSET plus translation) gives back a value exactly.

Both conversions are exact by construction, not by tolerance. Parsing uses Clinger's
fast path (a mantissa below 2**53 times an exactly representable power of ten is one
correctly rounded IEEE operation) and proves every other candidate against the exact
rounding interval in integer arithmetic (up to 192 bits, as three uint64 limbs).
Formatting finds the shortest decimal inside the exact rounding interval (the same
integers; the method of Steele & White and of Ryu). The rare values outside the ranges
these cover (subnormals; |x| below ~1e-39 or above ~1e16 when formatting; decimal
exponents outside -54..22, mantissas over 19 digits or tokens over 24 bytes when
parsing) go to Python's own ``float``/``repr``, so the results never differ from them;
``tests/test_numtext.py`` compares both on hundreds of thousands of values of every kind.
"""

from __future__ import annotations

import functools
import re

import numpy as np

U64 = np.uint64
_ONES = U64(0x0101010101010101)
_HIGH = U64(0x8080808080808080)
_LOW7 = U64(0x7F7F7F7F7F7F7F7F)
_MASK32 = U64(0xFFFFFFFF)
_POW10_F = np.array([10.0 ** k for k in range(23)])  # exact doubles: 10**k for k <= 22
_POW10_I = np.array([10 ** k for k in range(19)], dtype=np.int64)


# ----------------------------------------------------------------------------- buffers
#: zero bytes before and after the data in a :func:`padded` buffer
PAD = 32


def preimage(forward, target: np.ndarray, guess: np.ndarray, ulps: int = 4, args: tuple = ()) -> np.ndarray:
    """float64 values ``c`` with ``forward(c, *args) == target`` where one lies within
    ``ulps`` steps of ``guess`` on either side (else ``guess``): the values a writer puts in
    a file so that the reader's conversion ``forward`` gives back exactly ``target``.

    forward : elementwise float64 function (e.g. ``np.deg2rad``); target, guess and each of
    ``args`` (further operands of ``forward``, e.g. a base it subtracts) : same shape
    """
    c = np.array(guess, dtype=np.float64, order="C")
    flat = c.reshape(-1)  # a view: C order
    want = np.broadcast_to(target, c.shape).reshape(-1)
    args = tuple(np.broadcast_to(a, c.shape).reshape(-1) for a in args)
    B = 1 << 13  # the check a block at a time: no temporary the size of the values
    miss = np.concatenate([np.flatnonzero(forward(flat[i: i + B], *(a[i: i + B] for a in args)) != want[i: i + B]) + i
                           for i in range(0, len(flat), B)] or [np.zeros(0, np.int64)])
    if miss.size:  # only the misses are searched (a few percent of the values): forward is elementwise
        search_preimage(forward, flat, miss, want[miss], ulps, tuple(a[miss] for a in args))
    return c


def search_preimage(forward, flat: np.ndarray, miss: np.ndarray, want: np.ndarray, ulps: int = 4,
                    args: tuple = ()) -> None:
    """The search of :func:`preimage` for the values whose guess missed, in place: the
    first of ``guess`` + 1, 2, .., ``ulps`` steps, then - 1, 2, .. with
    ``forward(c, *args) == want`` replaces the guess (none: it stays).

    flat : (M,) float64 guesses; miss : (n,) indices into it; want, each of ``args`` : (n,)
    """
    for direction in (np.inf, -np.inf):
        cand = flat[miss]
        for _ in range(ulps):
            if not miss.size:
                return
            cand = np.nextafter(cand, direction)
            hit = forward(cand, *args) == want
            flat[miss[hit]] = cand[hit]
            keep = ~hit
            miss, want, cand = miss[keep], want[keep], cand[keep]
            args = tuple(a[keep] for a in args)


def padded(data: bytes) -> np.ndarray:
    """``data`` as a uint8 array with :data:`PAD` zero bytes on both sides, so that 8-byte
    reads around any token stay inside the buffer (offsets into it are ``PAD + i``)."""
    buf = np.zeros(len(data) + 2 * PAD, np.uint8)
    buf[PAD: PAD + len(data)] = np.frombuffer(data, np.uint8)
    return buf


def _words(buf: np.ndarray) -> np.ndarray:
    """The 8 bytes starting at every offset of ``buf`` as little-endian uint64 (a view)."""
    return np.ndarray(shape=(len(buf) - 7,), dtype="<u8", buffer=buf, offset=0, strides=(1,))


def gather_ranges(pool: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """``pool[s0:s0+l0] + pool[s1:s1+l1] + ...`` as one uint8 array.

    A group of ranges at a time, each filling about :data:`_GATHER_BYTES` of the output:
    short ranges through one index gather per group, the groups of a few long ranges by
    slices (so no index array the size of the output is made: its pages cost more than
    the gather).
    pool : (P,) uint8; starts, lengths : (M,) int
    """
    lengths = np.asarray(lengths, np.int64).ravel()
    starts = np.asarray(starts, np.int64).ravel()
    ends = np.cumsum(lengths)  # (empty ranges take part as they are: np.repeat skips them)
    total = int(ends[-1]) if len(ends) else 0
    out = np.empty(total, np.uint8)
    if total == 0:
        return out
    itype = np.int32 if len(pool) < 2**31 - 1 and total < 2**31 - 1 else np.int64
    cuts = np.searchsorted(ends, np.arange(_GATHER_BYTES, total, _GATHER_BYTES), side="left") + 1
    bounds = [0] + np.unique(cuts[cuts < len(ends)]).tolist() + [len(ends)]
    for a, b in zip(bounds[:-1], bounds[1:]):
        o0 = int(ends[a] - lengths[a])
        o1 = int(ends[b - 1])
        if b - a <= 8:  # long ranges: copied as slices
            for s, e, n in zip(starts[a:b].tolist(), ends[a:b].tolist(), lengths[a:b].tolist()):
                out[e - n: e] = pool[s: s + n]
            continue
        n = lengths[a:b]
        idx = np.repeat((starts[a:b] - (ends[a:b] - n)).astype(itype), n)
        idx += np.arange(o0, o1, dtype=itype)
        np.take(pool, idx, out=out[o0:o1], mode="clip")  # ("raise" would buffer the output)
    return out


_GATHER_BYTES = 1 << 14


def splice(text: np.ndarray, start: np.ndarray, end: np.ndarray, pieces: "Pieces") -> np.ndarray:
    """``text`` with the byte ranges ``[start[i], end[i])`` replaced by the texts of
    ``pieces`` (value i by text i), in one gather; the bytes between the ranges are copied
    as runs, so the work grows with the number of ranges replaced, not of the text's values.

    text : (B,) uint8; start, end : (n,) int, ascending and disjoint
    """
    n = len(start)
    k = 2 if pieces.length[:, 1].any() else 1  # texts of one range (no exponents): two ranges a value
    piece_start = np.empty((n + 1, 1 + k), np.int64)
    piece_len = np.zeros((n + 1, 1 + k), np.int64)
    piece_start[0, 0] = 0  # the text from the end of the last range replaced
    piece_start[1:, 0] = end
    piece_len[:n, 0] = start
    piece_len[n, 0] = len(text)
    piece_len[:, 0] -= piece_start[:, 0]
    piece_start[:n, 1:] = pieces.start[:, :k] + len(text)
    piece_len[:n, 1:] = pieces.length[:, :k]
    return gather_ranges(np.concatenate([text, pieces.pool]), piece_start.ravel(), piece_len.ravel())


# ----------------------------------------------------------------------------- wide integers
# Numbers up to 2**192 as three uint64 limbs (low first), for exact rounding intervals.
_MAX_POW5 = 54  # 2 * 5**54 < 2**128: two limbs
_POW5_LO = np.array([(5 ** k) & (2**64 - 1) for k in range(_MAX_POW5 + 1)], dtype=np.uint64)
_POW5_HI = np.array([(5 ** k) >> 64 for k in range(_MAX_POW5 + 1)], dtype=np.uint64)
_POW5_2LO = np.array([(2 * 5 ** k) & (2**64 - 1) for k in range(_MAX_POW5 + 1)], dtype=np.uint64)
_POW5_2HI = np.array([(2 * 5 ** k) >> 64 for k in range(_MAX_POW5 + 1)], dtype=np.uint64)


def _mul_64x64(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact 128-bit products ``a * b`` of uint64 arrays as (high, low) words."""
    a0, a1 = a & _MASK32, a >> U64(32)
    b0, b1 = b & _MASK32, b >> U64(32)
    p00, p01, p10, p11 = a0 * b0, a0 * b1, a1 * b0, a1 * b1
    mid = (p00 >> U64(32)) + (p01 & _MASK32) + (p10 & _MASK32)  # < 3 * 2**32: no overflow
    low = (p00 & _MASK32) | (mid << U64(32))
    high = p11 + (p01 >> U64(32)) + (p10 >> U64(32)) + (mid >> U64(32))
    return high, low


def _times_pow5(x: np.ndarray, n: np.ndarray) -> tuple:
    """x * 5**n as three limbs, for uint64 x and 0 <= n <= 54."""
    h0, l0 = _mul_64x64(x, _POW5_LO[n])
    h1, l1 = _mul_64x64(x, _POW5_HI[n])
    p1 = h0 + l1
    return l0, p1, h1 + (p1 < h0).astype(U64)


def _add(a: tuple, b: tuple) -> tuple:
    r0 = a[0] + b[0]
    c0 = (r0 < a[0]).astype(U64)
    t = a[1] + b[1]
    r1 = t + c0
    c1 = ((t < a[1]) | (r1 < t)).astype(U64)
    return r0, r1, a[2] + b[2] + c1


def _sub(a: tuple, b: tuple) -> tuple:
    """a - b for a >= b."""
    r0 = a[0] - b[0]
    c0 = (r0 > a[0]).astype(U64)
    t = a[1] - b[1]
    r1 = t - c0
    c1 = ((t > a[1]) | (r1 > t)).astype(U64)
    return r0, r1, a[2] - b[2] - c1


def _less(a: tuple, b: tuple) -> np.ndarray:
    return (a[2] < b[2]) | ((a[2] == b[2]) & ((a[1] < b[1]) | ((a[1] == b[1]) & (a[0] < b[0]))))


def _equal(a: tuple, b: tuple) -> np.ndarray:
    return (a[0] == b[0]) & (a[1] == b[1]) & (a[2] == b[2])


def _shift_left(x: np.ndarray, s: np.ndarray) -> tuple:
    """x * 2**s as three limbs, for uint64 x and 0 <= s < 128."""
    q, r = s >> 6, (s & 63).astype(U64)
    lo, hi = x << r, np.where(r > U64(0), x >> (U64(64) - r), U64(0))
    zero = np.zeros_like(x)
    return (np.where(q == 0, lo, zero), np.where(q == 0, hi, np.where(q == 1, lo, zero)),
            np.where(q == 1, hi, np.where(q == 2, lo, zero)))


def _shift_right(a: tuple, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """floor(a / 2**s) for 0 <= s < 192, whether that fits 64 bits, and whether the
    bits shifted out were all zero."""
    q = s >> 6
    r = (s & 63).astype(U64)
    a0, a1, a2 = a
    zero = np.zeros_like(a0)
    q0, q1 = q == 0, q == 1
    lo = np.where(q0, a0, np.where(q1, a1, a2))
    hi = np.where(q0, a1, np.where(q1, a2, zero))
    top = np.where(q0, a2, zero)
    floor = (lo >> r) | (hi << (U64(64) - r))  # numpy shifts by 64 give 0
    fits = ((hi >> r) == U64(0)) & (top == U64(0))
    below = (lo & ((U64(1) << r) - U64(1))) == U64(0)
    below &= q0 | (a0 == U64(0)) & (q1 | (a1 == U64(0)))
    return floor, fits, below


# ----------------------------------------------------------------------------- parsing
def _lane_eq(w: np.ndarray, byte: int) -> np.ndarray:
    """0x80 in every byte lane of ``w`` equal to ``byte``, else 0 (exact, any lane value)."""
    z = w ^ (U64(byte) * _ONES)
    return ~(((z & _LOW7) + _LOW7) | z | _LOW7)


def _digit_lanes(w: np.ndarray) -> np.ndarray:
    """0x80 in every byte lane of ``w`` holding an ASCII digit (lanes must be < 0x80)."""
    ge0 = ((w & _LOW7) + U64(0x50) * _ONES) & _HIGH  # lane + 0x50 >= 0x80  <=>  lane >= '0'
    ge10 = ((w & _LOW7) + U64(0x46) * _ONES) & _HIGH  # lane >= ':'
    return ge0 & ~ge10 & ~(w & _HIGH)


def _eight_digits(v: np.ndarray) -> np.ndarray:
    """Integer value of 8 digit lanes (lane 0 most significant, values 0..9), SWAR, in
    place: ``v`` (uint64, an array of the caller's to overwrite) holds it after the call."""
    v *= U64(2561)
    v >>= U64(8)
    v &= U64(0x00FF00FF00FF00FF)
    v *= U64(6553601)
    v >>= U64(16)
    v &= U64(0x0000FFFF0000FFFF)
    v *= U64(42949672960001)
    v >>= U64(32)
    return v


def parse_decimals(buf: np.ndarray, start: np.ndarray, length: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Values of the tokens ``buf[start:start+length]``, exactly as ``float()`` reads them.

    buf : (B,) uint8 from :func:`padded` (ASCII); start : (N,) int offsets into ``buf``
    (each >= PAD); length : (N,) int >= 1
    returns : values (N,) float64 and plain (N,) bool; where ``plain`` is False the token
        is not a plain decimal ``[+-]digits[.digits][(e|E)[+-]digits]`` and its value is
        0: the caller decides what it is
    """
    return _parse(buf, np.asarray(length, np.int64), np.asarray(start, np.int64))


def parse_decimals_ending(buf: np.ndarray, end: np.ndarray, length: np.ndarray | None = None,
                          first: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """:func:`parse_decimals` of the tokens ``buf[end-length:end]``, with no array the
    size of the tokens made but the results (for texts of millions of numbers).

    buf : (B,) uint8 text (need not be :func:`padded`); end : (N,) int, ascending, each >= 8;
    length : (N,) int >= 1, or None: the tokens are one byte apart, token i is
    ``buf[end[i-1]+1:end[i]]`` and token 0 ``buf[first:end[0]]``
    """
    end = np.asarray(end)
    values = np.empty(len(end), np.float64)
    plain = np.empty(len(end), bool)
    words = _words(buf)
    B = _PARSE_BLOCK
    for b in range(0, len(end), B):  # blocks small enough for the cache (and malloc's free lists)
        e = end[b: b + B].astype(np.int64)  # (numpy indexes fastest with its own int)
        if length is not None:
            n = length[b: b + B].astype(np.int64)
        else:
            n = np.empty(len(e), np.int64)
            n[0] = e[0] - (end[b - 1] + 1 if b else first)
            np.subtract(e[1:], e[:-1], out=n[1:])
            n[1:] -= 1
        values[b: b + B], plain[b: b + B] = _parse_tail(words, e, n, own=True)
    rest = np.flatnonzero(~plain)
    if not rest.size:
        return values, plain
    e = end[rest].astype(np.int64)
    if length is not None:
        n = np.asarray(length)[rest].astype(np.int64)
    else:
        n = e - np.where(rest > 0, end[np.maximum(rest - 1, 0)].astype(np.int64) + 1, first)
    # "-123.4567": a '-' and 8 bytes without one, which the word reader takes
    nine = np.flatnonzero((n == 9) & (buf[e - 9] == 45) & (buf[e - 8] != 45))
    if nine.size:
        v, ok = _parse_tail(words, e[nine], np.full(len(nine), 8, np.int64))
        values[rest[nine]], plain[rest[nine]] = -v, ok
        left = np.flatnonzero(~plain[rest])
        rest, e, n = rest[left], e[left], n[left]
    if rest.size:  # the other shapes: copied out back to back (the readers mask by length), padded
        at = np.cumsum(n) - n + PAD
        values[rest], plain[rest] = _parse_others(padded(gather_ranges(buf, e - n, n).tobytes()), at, n)
    return values, plain


def _parse(buf, length, start):
    """:func:`parse_decimals` of tokens (start, length) into a :func:`padded` ``buf``."""
    values = np.empty(len(length), np.float64)
    plain = np.empty(len(length), bool)
    words = _words(buf)
    B = _PARSE_BLOCK
    for b in range(0, len(length), B):  # blocks small enough for the cache (and malloc's free lists)
        n = length[b: b + B]
        values[b: b + B], plain[b: b + B] = _parse_tail(words, start[b: b + B] + n, n)
    rest = np.flatnonzero(~plain)
    if rest.size:  # the other shapes, as a compact set (arrays the size of these few)
        values[rest], plain[rest] = _parse_others(buf, start[rest], length[rest])
    return values, plain


def _parse_others(buf, start, length):
    """:func:`parse_decimals` of tokens that are not ``[-]digits[.digits]`` of <= 8 bytes."""
    words = _words(buf)
    values = np.zeros(len(start), np.float64)
    plain = np.zeros(len(start), bool)
    rest = np.arange(len(start))
    few = rest[length[rest] <= 8]  # "+5", ".5": the left-aligned reader takes every short shape
    if few.size:
        v, ok = _parse_short(words[start[few]], length[few])
        values[few[ok]], plain[few[ok]] = v[ok], True
        rest = np.flatnonzero(~plain)
    nine = rest[length[rest] == 9]  # a sign and 8 bytes: "-0.395121"
    if nine.size:
        m, frac, _, negative, ok = _signed_parts(buf, start[nine], length[nine])
        v = m.astype(np.float64) / _POW10_F[frac]
        values[nine[ok]], plain[nine[ok]] = np.where(negative, -v, v)[ok], True
        rest = np.flatnonzero(~plain)
    short_e = rest[length[rest] <= 17]  # C's "3.64024e-015": two short parts
    if short_e.size:
        v, ok = _parse_exponent_short(buf, start[short_e], length[short_e])
        values[short_e[ok]], plain[short_e[ok]] = v[ok], True
        rest = np.flatnonzero(~plain)
    fits = length[rest] <= 24
    i = rest[fits]
    if i.size:
        values[i], plain[i] = _parse_words(buf, start[i], length[i])
    for k in rest[~fits].tolist():  # longer than any repr: Python's float decides
        token = buf[start[k]: start[k] + length[k]].tobytes()
        if _PLAIN.fullmatch(token):
            values[k], plain[k] = float(token), True
    return values, plain


_BLOCK = 8192
_PARSE_BLOCK = 16384
_C30 = U64(0x30) * _ONES
_C76 = U64(0x76) * _ONES
_COMPRESS_LOW = U64(0x0102040810204080)  # gathers the low bits of 8 lanes into one byte (lane i -> bit i)


@functools.lru_cache(maxsize=1)
def _tail_tables():
    """Tables of :func:`_parse_tail`, per key = body length n (1..8; 9: longer) << 8 | the
    8-bit mask of its non-digit lanes.

    The token's last n bytes sit in lanes 8 - n .. 7 of the word ending at its end. A valid
    shape has at most a '-' in its first lane and one '.' after it, and a digit. Tables:
    ``keep`` (per n) the token's lanes; per key what its non-digit lanes hold after the xor
    with '0' (``0x1D`` the sign, ``0x1E`` the dot; an invalid key asks for a value no
    such lane can hold), the integer digits' lanes (which move up one lane to close the
    dot's gap) and the divisor ``10**fraction digits``, negative after a sign.
    """
    keep = np.zeros(10, np.uint64)
    size = 10 << 8
    text = np.ones(size, np.uint64)  # invalid: a non-digit lane holds >= 10, never 1
    integer = np.zeros(size, np.uint64)
    divisor = np.ones(size, np.float64)
    for n in range(1, 9):
        first = 8 - n
        keep[n] = (2**64 - 1) ^ ((1 << (8 * first)) - 1)
        for holes in range(0, 256, 1 << first):  # non-digit lanes inside the token only
            sign = holes & (1 << first)  # a non-digit first lane must be the '-'
            dot = holes & ~sign
            if dot & (dot - 1) or n - bool(sign) - bool(dot) < 1:
                continue  # two dots, or no digit ("-", ".", "-.")
            key = n << 8 | holes
            text[key] = 0
            p = 1.0
            if sign:
                text[key] |= 0x1D << (8 * first)
            if dot:
                d = dot.bit_length() - 1
                text[key] |= 0x1E << (8 * d)
                integer[key] = ((1 << (8 * d)) - 1) ^ ((1 << (8 * first)) - 1)
                p = 10.0 ** (7 - d)
            divisor[key] = -p if sign else p
    return keep, text, integer, divisor


def _parse_tail(words: np.ndarray, end: np.ndarray, length: np.ndarray, own: bool = False) -> tuple:
    """Tokens of <= 8 bytes ``[-]digits[.digits]`` (a '.' not first), read from the word
    that ends where the token ends: values and whether the token had that shape.

    One word and a table row per token, no shifts by the token's length: the most common
    numbers of a capture (``-17.3198``, ``0.0000``) in about twenty array operations.
    words : :func:`_words` of a :func:`padded` buffer; end, length : (N,) int64 (with
    ``own``: arrays of the caller's that may be overwritten)
    """
    keep, text, integer, divisor = _tail_tables()
    n = np.minimum(length, 9, out=length if own else None)
    end = np.subtract(end, 8, out=end if own else None)
    t = words[end]
    t ^= _C30  # digit lanes now hold 0..9
    t &= keep[n]  # lanes before the token 0
    h = t & _LOW7
    h += _C76
    h |= t
    h &= _HIGH  # 0x80 in every lane of the token >= 10: not a digit
    h >>= U64(7)
    mask = h * U64(0xFF)  # those lanes
    h *= _COMPRESS_LOW
    h >>= U64(56)
    key = h.view(np.int64)
    n <<= 8
    key |= n
    want = text[key]
    mask &= t
    ok = mask == want  # the sign lane holds '-', the dot lane '.' (and the key's shape is valid)
    t -= want  # (where ok) just the digits
    v = t & integer[key]
    v *= U64(255)  # v << 8 - v: the integer digits move up one lane, into the dot's
    v += t
    value = _eight_digits(v).view(np.int64).astype(np.float64)  # (< 10**8: the same integer)
    value /= divisor[key]  # m < 10**8 and 10**k exact: one rounding, as float()
    return value, ok


@functools.lru_cache(maxsize=1)
def _short_tables():
    """Per key of an 8-byte token: what its non-digit lanes may be, and where its digits are.

    A token of length n <= 8 is [sign] digits [. digits]: lane 0 may be a sign, one lane a
    dot. Key = the 8-bit mask of non-digit lanes | min(n, 9) << 8 | (lane 0 is '+' or '-')
    << 12 (n = 9: longer than a word, never valid). Tables: whether the shape is valid, the
    lane mask of the dot, the fraction digit count, and the digit lanes before and after
    the dot (those before it move up one lane to close its gap; a sign lane is neither).
    """
    size = 1 << 13
    valid = np.zeros(size, bool)
    dot_at = np.zeros(size, np.uint64)
    frac = np.zeros(size, np.int64)
    low = np.zeros(size, np.uint64)
    high = np.zeros(size, np.uint64)
    lane = lambda i, j: (1 << (8 * j)) - (1 << (8 * i))  # noqa: E731  (lanes i..j-1)
    for n in range(1, 9):
        lanes = (1 << n) - 1
        for holes in range(256):
            if holes & ~lanes or not lanes & ~holes:
                continue  # beyond the token, or no digit
            for sign in (0, 1):
                if sign and not holes & 1:
                    continue
                rest = holes & ~1 if sign else holes
                if rest & (rest - 1):
                    continue  # more than one dot (or a second sign)
                key = holes | n << 8 | sign << 12
                valid[key] = True
                if rest:
                    k = rest.bit_length() - 1
                    dot_at[key] = 0xFF << (8 * k)
                    frac[key] = n - 1 - k
                    low[key] = lane(sign, k)
                    high[key] = lane(k + 1, n)
                else:
                    high[key] = lane(sign, n)
    return valid, dot_at, frac, low, high


_KEEP = np.array([(1 << (8 * n)) - 1 for n in range(9)] + [2**64 - 1], dtype=np.uint64)
_ALIGN = np.array([8 * (8 - n) for n in range(9)] + [0], dtype=np.uint64)
_BEFORE_DOT = (np.arange(23)[None, :] < np.arange(23)[:, None]).astype(np.uint8)  # [dot column, column]


def _parse_short(w: np.ndarray, length: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tokens of <= 8 bytes without exponent (``[+-]digits[.digits]``), one word each."""
    m, frac, _, negative, ok = _short_parts(w, length)
    value = m.astype(np.float64) / _POW10_F[frac]  # m < 10**8, 10**frac exact: one rounding, as float()
    return np.where(negative, -value, value), ok


def _short_parts(w: np.ndarray, length: np.ndarray) -> tuple:
    """The parts of tokens of <= 8 bytes ``[+-]digits[.digits]`` read from their words.

    w : (N,) uint64, the 8 bytes from each token's start; length : (N,) int
    returns : digits m (N,) uint64 (< 10**8), fraction digits (N,) int64, whether there is
        a dot, whether the sign is '-', and ok (the shape is that, length <= 8)
    """
    valid, dot_at, frac, low, high = _short_tables()
    n = np.minimum(length, 9)
    t = (w ^ (U64(0x30) * _ONES)) & _KEEP[n]  # digit lanes now hold 0..9, lanes past the token 0
    hole = (((t & _LOW7) + U64(0x76) * _ONES) | t) & _HIGH  # lanes >= 10: not digits
    lane0 = w & U64(0xFF)
    negative = lane0 == U64(0x2D)
    sign = negative | (lane0 == U64(0x2B))
    key = (_lane_bits(hole) | (n.astype(U64) << U64(8)) | (sign.astype(U64) << U64(12))).view(np.int64)
    d = dot_at[key]
    ok = valid[key] & ((w & d) == (U64(0x2E) * _ONES & d))  # the dot lane holds a dot
    v = ((t & low[key]) << U64(8)) | (t & high[key])  # the digits, the dot's gap closed
    return _eight_digits(v << _ALIGN[n]), frac[key], d != U64(0), negative, ok


def _signed_parts(buf: np.ndarray, start: np.ndarray, length: np.ndarray) -> tuple:
    """:func:`_short_parts` of tokens read from ``buf``, a sign and 8 more bytes included
    (``-0.395121``): the word then starts after the sign."""
    first = buf[start]
    sign = (first == 0x2D) | (first == 0x2B)
    skip = sign & (length == 9)
    m, frac, dot, negative, ok = _short_parts(_words(buf)[start + skip], length - skip)
    after = buf[start + skip]
    ok &= ~(skip & ((after == 0x2D) | (after == 0x2B)))  # one sign at most
    return m, frac, dot, np.where(skip, first == 0x2D, negative), ok


def _parse_exponent_short(buf: np.ndarray, start: np.ndarray, length: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tokens ``mantissa (e|E) exponent`` whose mantissa is a :func:`_short_parts` token
    and whose exponent is ``[+-]digits`` of <= 7 bytes (C's ``3.64024e-015``): values and
    whether they are proven exact (others go to the general reader)."""
    words = _words(buf)
    tail = words[start + length - 8]  # right-aligned: the exponent's last digit in lane 7
    inside = ~(_KEEP[np.clip(8 - length, 0, 8)])  # lanes of the token (the last min(len, 8) bytes)
    e_bits = _lane_bits(_lane_eq(tail | (_ONES * U64(0x20)), 0x65) & inside & _HIGH)
    one_e = (e_bits != U64(0)) & ((e_bits & (e_bits - U64(1))) == U64(0))
    lane = _single_bit_index(e_bits)
    r = 7 - lane  # exponent bytes after the e
    mlen = length - r - 1
    ok = one_e & (r >= 1) & (mlen >= 1) & (mlen <= 9)
    m, frac, _, negative, ok_m = _signed_parts(buf, start, np.where(ok, mlen, 1))
    e, e_frac, e_dot, e_neg, ok_e = _short_parts(words[start + np.where(ok, mlen + 1, 0)], np.where(ok, r, 1))
    ok &= ok_m & ok_e & ~e_dot
    q = np.where(e_neg, -e.astype(np.int64), e.astype(np.int64)) - frac
    mag, exact = _scale(m, q, ok)
    return np.where(negative, -mag, mag), ok & exact


_PLAIN = re.compile(rb"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_COMPRESS = U64(0x0102040810204080)  # gathers the 0x80 bits of 8 lanes into one byte


def _lane_bits(m: np.ndarray) -> np.ndarray:
    """The 0x80-per-lane mask of a word as 8 bits (lane i -> bit i)."""
    return ((m >> U64(7)) * _COMPRESS) >> U64(56)


def _single_bit_index(bits: np.ndarray) -> np.ndarray:
    """Index of the one set bit of each value (0 for none)."""
    _, exp = np.frexp(bits.astype(np.float64))  # exact for powers of two
    return np.maximum(exp - 1, 0).astype(np.int64)


def _run_value(words, start, a, b):
    """Integer value of the digit bytes [a, b) of each token (b - a <= 24), and whether
    it fits 64 bits. Words are read right-aligned at b, so the last lane is the last digit."""
    r = b - a
    value = np.zeros(len(a), np.uint64)
    fits = np.ones(len(a), bool)
    for k, scale in ((0, 1), (1, 10**8), (2, 10**16)):
        need = r > 8 * k
        if not need.any():
            break
        i = np.flatnonzero(need)
        w = words[start[i] + b[i] - 8 * (k + 1)]
        skip = np.clip(8 * (k + 1) - r[i], 0, 8).astype(U64)  # leading lanes before the run
        keep = np.where(skip >= U64(8), U64(0), ~U64(0) << (U64(8) * np.minimum(skip, U64(7))))
        part = _eight_digits((w & keep) - (keep & (U64(0x30) * _ONES)))
        if k == 2:
            fits[i] = part <= U64(1843)  # 1843 * 10**16 + 10**16 - 1 < 2**64
        value[i] += part * U64(scale)
    return value, fits


def _parse_words(buf, start, length):
    """Plain decimals of up to 24 bytes: classified and converted 8 bytes at a time."""
    n = len(start)
    words = _words(buf)
    V = (U64(1) << length.astype(U64)) - U64(1)  # one bit per byte of the token
    digit = np.zeros(n, np.uint64)
    dot = np.zeros(n, np.uint64)
    exp = np.zeros(n, np.uint64)
    sign = np.zeros(n, np.uint64)
    for k in range(3):
        inside = np.clip(length - 8 * k, 0, 8)
        if not inside.any():
            break
        keep = np.where(inside >= 8, ~U64(0), (U64(1) << (U64(8) * inside.astype(U64))) - U64(1)) & _HIGH
        w = words[start + 8 * k]
        sh = U64(8 * k)
        digit |= _lane_bits(_digit_lanes(w) & keep) << sh
        dot |= _lane_bits(_lane_eq(w, 0x2E) & keep) << sh
        exp |= _lane_bits(_lane_eq(w | (_ONES * U64(0x20)), 0x65) & keep) << sh
        sign |= _lane_bits((_lane_eq(w, 0x2D) | _lane_eq(w, 0x2B)) & keep) << sh
    one = U64(1)
    has_e = exp != 0
    ok = ((digit | dot | exp | sign) == V) & ((dot & (dot - one)) == 0) & ((exp & (exp - one)) == 0)
    ok &= ~((dot != 0) & has_e & (dot > exp))
    ok &= (sign & ~(one | (exp << one))) == 0  # signs: first byte, or right after the e
    mant_region = np.where(has_e, exp - one, V)
    ok &= (digit & mant_region) != 0
    ok &= ~has_e | ((digit & V & ~((exp << one) - one)) != 0)
    pe = np.where(has_e, _single_bit_index(exp), length)
    pd = np.where(dot != 0, _single_bit_index(dot), pe)
    s0 = (sign & one).astype(np.int64)
    int_val, int_fits = _run_value(words, start, s0, pd)
    frac_start = np.minimum(pd + 1, pe)
    frac_val, frac_fits = _run_value(words, start, frac_start, pe)
    f = pe - frac_start
    exp_sign = ((sign >> np.minimum(pe + 1, 63).astype(U64)) & one).astype(bool) & has_e
    e_start = np.where(has_e, pe + 1 + exp_sign, length)
    e_val, _ = _run_value(words, start, e_start, length)
    e_digits = length - e_start
    # m = int * 10**f + frac, exactly when it stays below 10**19
    fast = ok & int_fits & frac_fits & (e_digits <= 6) & (f <= 24)
    int_digits = digit_count(int_val.astype(np.int64))
    fast &= (int_val == U64(0)) | (int_digits + f <= 19)
    m = np.where(int_val == U64(0), frac_val, int_val * U64(10) ** np.minimum(f, 19).astype(U64) + frac_val)
    negative_exp = buf[np.minimum(start + pe + 1, len(buf) - 1)] == 45
    e = e_val.astype(np.int64)
    q = np.where(has_e & negative_exp, -e, e) - f
    mag, exact = _scale(m, q, fast)
    values = np.where(buf[start] == 45, -mag, mag)
    for k in np.flatnonzero(ok & ~exact).tolist():  # what the fast paths cannot prove: Python's float
        values[k] = float(buf[start[k]: start[k] + length[k]].tobytes())
    return values, ok


def _scale(m: np.ndarray, q: np.ndarray, fast: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """|value| = m * 10**q rounded to float64 where it can be proven; and where it was.

    m : (N,) uint64; q : (N,) int decimal exponent
    """
    n = len(m)
    out = np.zeros(n, np.float64)
    exact = fast & (m == U64(0))
    # Clinger: m and 10**|q| are exact doubles, one IEEE multiply/divide rounds correctly.
    cl = fast & (m != U64(0)) & (m <= U64(2**53)) & (np.abs(q) <= 22)
    qa = np.minimum(np.abs(q), 22)
    mf = m.astype(np.float64)
    out = np.where(cl & (q >= 0), mf * _POW10_F[qa], np.where(cl, mf / _POW10_F[qa], out))
    exact |= cl
    # Others with q in [-54, 0]: a float candidate, proven (or moved by an ulp) against
    # the exact rounding interval.
    big = fast & ~exact & (m != U64(0)) & (q >= -_MAX_POW5) & (q <= 0)
    if big.any():
        i = np.flatnonzero(big)
        v, ok = _divide_pow10(m[i], -q[i])
        out[i[ok]] = v[ok]
        exact[i[ok]] = True
    return out, exact


def _divide_pow10(m: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """round(m / 10**k) to float64 for uint64 m and 0 <= k <= 54, proven exactly.

    A candidate y = fl(fl(m) / fl(10**k)) is within a few ulps. For y = M * 2**E the
    true quotient rounds to y iff it lies in y's rounding interval: with 10**k = 5**k *
    2**k, ``(4M - 2) * 5**k <= m * 2**(2 - E - k) <= (4M + 2) * 5**k`` (4M - 1 below a
    power of two; ends included for an even M), compared as exact wide integers. The
    candidate and its neighbours are tried; a value none of them proves is left to Python.
    """
    y0 = m.astype(np.float64) / 10.0 ** k.astype(np.float64)
    result = np.zeros(len(m), np.float64)
    proven = np.zeros(len(m), bool)
    for step in (0, 1, -1, 2, -2):
        y = y0
        for _ in range(abs(step)):
            y = np.nextafter(y, np.inf if step > 0 else 0.0)
        ok = _rounds_to(m, k, y) & ~proven
        result[ok] = y[ok]
        proven |= ok
        if proven.all():
            break
    return result, proven


def _rounds_to(m, k, y):
    """Whether m / 10**k (exact rational) rounds to the positive normal double y."""
    bits = y.view(np.uint64)
    frac = bits & U64(2**52 - 1)
    bexp = (bits >> U64(52)).astype(np.int64)
    M = frac | U64(2**52)
    E = bexp - 1075
    shift = 2 - E - k
    ok = (bexp >= 1) & (shift >= 0) & (shift < 128)
    mid = _times_pow5(U64(4) * M, k)
    step = _times_pow5(np.full_like(M, 2), k)
    gap_below = np.where((frac == U64(0)) & (bexp > 1), U64(1), U64(2))  # a power of two: closer below
    up = _add(mid, step)
    down = _sub(mid, _times_pow5(gap_below, k))
    v = _shift_left(m, np.clip(shift, 0, 127))
    even = (M & U64(1)) == U64(0)
    below_up = _less(v, up) | (even & _equal(v, up))
    above_down = _less(down, v) | (even & _equal(v, down))
    return ok & below_up & above_down


# ----------------------------------------------------------------------------- formatting
@functools.lru_cache(maxsize=1)
def _digit_table() -> np.ndarray:
    """(10000,) uint32: the four ASCII digits of 0000..9999 as little-endian bytes."""
    k = np.arange(10000, dtype=np.uint32)
    d = [48 + (k // 1000) % 10, 48 + (k // 100) % 10, 48 + (k // 10) % 10, 48 + k % 10]
    return d[0] | (d[1] << 8) | (d[2] << 16) | (d[3] << 24)


def digit_count(d: np.ndarray) -> np.ndarray:
    """Number of decimal digits of non-negative int64 values (1 for 0)."""
    return np.maximum(np.searchsorted(_POW10_I, d, side="right"), 1).astype(np.int64)


def digits_text(d: np.ndarray) -> np.ndarray:
    """Decimal digits of non-negative int64 values, right-aligned in 20 columns.

    d : (N,) int64; returns (N, 20) uint8 ASCII with leading '0's
    """
    d = np.asarray(d, np.int64)
    table = _digit_table()
    groups = np.full((len(d), 5), table[0], np.uint32)  # "0000"
    top = int(d.max()) if len(d) else 0
    for g in range(4, -1, -1):  # least significant four digits first (no slow modulo)
        rest = d // 10000
        groups[:, g] = table[d - rest * 10000]
        d = rest
        if top < 10000 ** (5 - g):  # the remaining groups are all "0000"
            break
    return groups.view(np.uint8).reshape(-1, 20)


def _bounds(M, E, small_gap, n):
    """x * 10**n and the ends of x's rounding interval scaled alike, x = M * 2**E.

    In units of 2**(E-2): x = 4M, ends 4M + 2 and 4M - 2 (4M - 1 when x is a power of
    two, whose lower neighbour is closer). Times 10**n = 5**n * 2**n: wide integers
    shifted right by s = 2 - E - n. Values whose product fits 128 bits and whose cut lies
    in the low word (|x| >= 1e-6, most) take a two-limb path, the others three limbs.
    returns : ok, and for x, the upper end, the lower end: (floor, bits below were zero);
        and for x whether frac(B) compares to 1/2 as -1, 0, 1
    """
    s = 2 - E - n
    ok = (n >= 0) & (n <= _MAX_POW5) & (s >= 1) & (s < 190)
    nn = np.clip(n, 0, _MAX_POW5)
    s = np.clip(s, 1, 189)
    two = (nn <= 22) & (s < 64)
    if two.all():  # values from ~1e-6 up: most
        fv, v_zero, fu, u_zero, fl, l_zero, half, fits = _bounds_two(M, small_gap, nn, s)
        return ok & fits, (fv, v_zero), (fu, u_zero), (fl, l_zero), half
    else:
        i, j = np.flatnonzero(two), np.flatnonzero(~two)
        parts = [(i, _bounds_two(M[i], small_gap[i], nn[i], s[i])), (j, _bounds_wide(M[j], small_gap[j], nn[j], s[j]))]
    out = [np.empty(len(M), U64), np.empty(len(M), bool), np.empty(len(M), U64), np.empty(len(M), bool),
           np.empty(len(M), U64), np.empty(len(M), bool), np.empty(len(M), np.int64), np.empty(len(M), bool)]
    for idx, got in parts:
        for o, g in zip(out, got):
            o[idx] = g
    fv, v_zero, fu, u_zero, fl, l_zero, half, fits = out
    return ok & fits, (fv, v_zero), (fu, u_zero), (fl, l_zero), half


def _bounds_two(M, small_gap, n, s):
    """:func:`_bounds` with 4M * 5**n < 2**107 and the cut in the low word (s < 64).

    With P = 4M * 5**n = fv * 2**s + r (r < 2**s < 2**63), the ends P + 2 * 5**n and
    P - 5**n or P - 2 * 5**n (< 2**53 from P) differ from fv * 2**s by r + 2 * 5**n and
    r - step, which fit one word: the bounds are fv plus those shifted right by s.
    """
    h, l = _mul_64x64(U64(4) * M, _POW5_LO[n])
    su = s.astype(U64)
    fv = (l >> su) | ((h << (U64(63) - su)) << U64(1))  # h << (64 - s), with s < 64
    fits = (h >> su) == U64(0)
    low_bits = (U64(1) << su) - U64(1)
    r = l & low_bits
    up = r + _POW5_2LO[n]
    down = r.view(np.int64) - np.where(small_gap, _POW5_LO[n], _POW5_2LO[n]).view(np.int64)
    fu = fv + (up >> su)
    fl = fv + (down >> s).view(U64)  # an arithmetic shift: floor for a negative difference
    u_zero = (up & low_bits) == U64(0)
    l_zero = (down & low_bits.view(np.int64)) == 0
    half_way = U64(1) << (su - U64(1))
    half = np.where(r < half_way, -1, np.where(r == half_way, 0, 1))
    return fv, r == U64(0), fu, u_zero, fl, l_zero, half, fits


def _bounds_wide(M, small_gap, n, s):
    """:func:`_bounds` in three limbs (5**n up to 2**128, the cut anywhere)."""
    zero = np.zeros_like(M)
    mid = _times_pow5(U64(4) * M, n)
    five = (_POW5_LO[n], _POW5_HI[n], zero)
    two_five = (_POW5_2LO[n], _POW5_2HI[n], zero)
    up = _add(mid, two_five)
    down = _sub(mid, tuple(np.where(small_gap, f, t) for f, t in zip(five, two_five)))
    fu, fits_u, u_zero = _shift_right(up, s)
    fl, _, l_zero = _shift_right(down, s)
    f2, fits2, below2 = _shift_right(mid, s - 1)
    return _finish_bounds(fu, u_zero, fl, l_zero, f2, below2, fits_u & fits2)


def _finish_bounds(fu, u_zero, fl, l_zero, f2, below2, fits):
    fv = f2 >> U64(1)
    half_bit = (f2 & U64(1)) == U64(1)
    v_zero = ~half_bit & below2
    half = np.where(~half_bit, -1, np.where(below2, 0, 1))
    return fv, v_zero, fu, u_zero, fl, l_zero, half, fits


def _shortest_digits(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Shortest round-trip digits of positive finite doubles in the fast range.

    x : (N,) float64 > 0
    returns : D (N,) int64 without trailing zeros, exponent q (N,) with value D * 10**q,
        its digit count (N,), and ok (N,) bool (False: outside [~1e-39, ~1e16] or
        subnormal: use repr)
    """
    bits = x.view(np.uint64)
    frac = bits & U64(2**52 - 1)
    bexp = (bits >> U64(52)).astype(np.int64)
    M = frac | U64(2**52)
    E = bexp - 1075
    small_gap = (frac == U64(0)) & (bexp > 1)
    with np.errstate(divide="ignore"):
        n = 16 - np.floor(np.log10(x)).astype(np.int64)  # aim: x * 10**n in [1e16, 1e17)
    ok, (fv, v_zero), (fu, u_zero), (fl, l_zero), half = _bounds(M, E, small_gap, n)
    # log10 can be one off next to a power of ten: move those one step and redo them.
    off = ok & ((fv < U64(10**16)) | (fv >= U64(10**17)))
    if off.any():
        i = np.flatnonzero(off)
        n[i] += np.where(fv[i] < U64(10**16), 1, -1)
        ok2, v2, u2, l2, h2 = _bounds(M[i], E[i], small_gap[i], n[i])
        ok[i], (fv[i], v_zero[i]), (fu[i], u_zero[i]), (fl[i], l_zero[i]), half[i] = ok2, v2, u2, l2, h2
    ok &= (bexp >= 1) & (fv >= U64(10**16)) & (fv < U64(10**17))
    inclusive = (M & U64(1)) == U64(0)  # round-half-even reads an even mantissa's ends back to it
    fv, fu, fl = fv.astype(np.int64), fu.astype(np.int64), fl.astype(np.int64)
    U = fu - (u_zero & ~inclusive)
    L = fl + (~l_zero | ~inclusive)
    # The most trailing zeros any integer in [L, U] has: that many digits can go. The
    # interval is at most ~23 wide (an ulp of x times 10**n < 1e17 / 2**52), so it holds
    # at most one multiple of 100, C: with one, C (its trailing zeros) is the answer;
    # else the nearest multiple of 10 in it, else the nearest integer (ties to even).
    ok &= (U - L) < 100
    C = (U // 100) * 100
    two = ok & (C >= L)
    r10 = fv - (fv // 10) * 10
    lo1 = fv - r10
    # up when B = fv + frac is past lo1 + 5, or on it with lo1 / 10 odd (ties to even)
    up1 = (r10 > 5) | ((r10 == 5) & (~v_zero | ((lo1 // 10) & 1 == 1)))
    pick1 = lo1 + 10 * up1
    # into [L, U]: L <= fv + 1 <= lo1 + 10 and lo1 <= fv <= U, so only lo1 can be below, lo1 + 10 above
    pick1 += 10 * (pick1 < L) - 10 * (pick1 > U)
    one = ok & ~two & ((U // 10) * 10 >= L)
    pick0 = np.clip(fv + ((half > 0) | ((half == 0) & (fv & 1 == 1))), L, U)
    D = np.where(one, pick1 // 10, pick0)
    j = one.astype(np.int64)
    # every pick lies in [1e16, 1e17] (L <= fv, 1e16 <= fv <= U < 1e17 + 23, and both are
    # multiples of 100): 17 digits, 18 for 1e17, less the ones dropped
    top = np.where(one, pick1, pick0) == 10**17
    if two.any():
        i = np.flatnonzero(two)
        c = C[i] // 100
        tz = np.full(len(i), 2, np.int64)
        for k in (8, 4, 2, 1):  # trailing zeros of c (< 10**15) in four halvings
            p = _POW10_I[k]
            q = c // p
            z = q * p == c
            c = np.where(z, q, c)
            tz += z * k
        D[i], j[i] = c, tz
        top[i] = C[i] == 10**17
    return np.where(ok, D, 0), j - n, np.where(ok, 17 + top - j, 1), ok


class Pieces:
    """Texts of N values as byte ranges of one pool: value i is
    ``pool[start[i, 0]:][:length[i, 0]] + pool[start[i, 1]:][:length[i, 1]]``.

    Callers splice these ranges into bigger texts (a whole AMC file) with one
    :func:`gather_ranges`, so no value ever becomes a Python string.
    """

    def __init__(self, pool: np.ndarray, start: np.ndarray, length: np.ndarray):
        self.pool, self.start, self.length = pool, start, length

    @property
    def lengths(self) -> np.ndarray:
        return self.length.sum(axis=1)

    def text(self) -> np.ndarray:
        """All texts back to back, (S,) uint8."""
        return gather_ranges(self.pool, self.start.ravel(), self.length.ravel())


def shortest_pieces(x: np.ndarray) -> Pieces:
    """``repr(v)`` of every finite float64, as :class:`Pieces`: mostly short decimals as
    texts back to back (:func:`shortest_texts`), else as :func:`_shortest_block` leaves them.

    x : (N,) float64, finite
    """
    x = np.ascontiguousarray(x, np.float64).ravel()
    start = np.zeros((len(x), 2), np.int64)
    length = np.zeros((len(x), 2), np.int64)
    if 2 * np.count_nonzero(_is_short(x)) >= len(x):
        pool, length[:, 0] = shortest_texts(x)
        start[:, 0] = np.cumsum(length[:, 0]) - length[:, 0]
        return Pieces(pool, start, length)
    pools, at = [], 0
    for i in range(0, len(x), _BLOCK):  # cache-sized work
        p = _shortest_block(x[i: i + _BLOCK])
        pools.append(p.pool)
        start[i: i + _BLOCK], length[i: i + _BLOCK] = p.start + at, p.length
        at += len(p.pool)
    return Pieces(np.concatenate(pools) if pools else np.zeros(0, np.uint8), start, length)


def shortest_texts(x: np.ndarray, sep: np.ndarray | None = None, sep_len: np.ndarray | None = None) -> tuple:
    """``repr`` of every finite float64, back to back, each followed by its separator
    bytes when ``sep`` is given: (S,) uint8 text and (N,) int64 lengths (with separators).

    The short decimals of a capture a block at a time in 32-byte rows (:func:`_short_reprs`);
    all other values together beforehand (:func:`_shortest_block`, whose cost per call
    would otherwise be paid in every block).
    x : (N,) float64; sep : (N, 2) uint8; sep_len : (N,) int, 1 or 2
    """
    texts, lengths = _text_blocks(x, sep, sep_len)
    if not texts:
        return np.zeros(0, np.uint8), np.zeros(0, np.int64)
    return np.concatenate(texts), np.concatenate(lengths)


def _text_blocks(x: np.ndarray, sep, sep_len) -> tuple[list, list]:
    """:func:`shortest_texts` as a list of texts and a list of lengths, one per block."""
    x = np.ascontiguousarray(x, np.float64).ravel()
    B = _WRITE_BLOCK
    short = np.concatenate([_is_short(x[i: i + B]) for i in range(0, len(x), B)] or [np.zeros(0, bool)])
    other = np.flatnonzero(~short)
    o_text, o_len = _general_texts(x[other], sep[other] if sep is not None else None,
                                   sep_len[other] if sep is not None else None)
    o_end = np.cumsum(o_len)
    rows = np.empty((min(B, len(x)), 4), np.uint64)
    texts, lengths = [], []
    for i in range(0, len(x), B):
        a, b = np.searchsorted(other, [i, i + B]).tolist()  # the other values of this block
        e0, e1 = (int(o_end[a - 1]) if a else 0), (int(o_end[b - 1]) if b else 0)
        t, n = _repr_block(x[i: i + B], sep[i: i + B] if sep is not None else None,
                           sep_len[i: i + B] if sep is not None else None, other[a:b] - i, o_text[e0:e1], o_len[a:b],
                           rows)
        texts.append(t)
        lengths.append(n)
    return texts, lengths


def shortest_lines(values: np.ndarray, newline: str = "\n", head: bytes = b"") -> bytes:
    """``head``, then lines of ``repr`` texts: row t of ``values`` as its C numbers one
    space apart, then ``newline`` ("\\n" or "\\r\\n"), for the T rows.

    Every value's text and separator become little-endian words that start where the text
    starts (:func:`_small_words` for decimals of at most 8 fraction digits below 1e4,
    most of a capture; :func:`_general_words` for the others, all of them beforehand),
    and the words are written at their texts' offsets, a block at a time
    (:func:`_block_text`): no index array the size of the output, no per-byte gather.
    values : (T, C) float64, finite, C >= 1
    """
    T, C = values.shape
    nl = newline.encode("ascii")
    if not 1 <= len(nl) <= 2:
        raise ValueError(f"newline must be 1 or 2 bytes (\\n, \\r\\n), got {newline!r}")
    x = np.ascontiguousarray(values, np.float64).reshape(-1)
    N = len(x)
    if N == 0:
        return bytes(head)
    lines = max(1, _LINE_BLOCK // C)
    B = lines * C  # whole lines a block: the same separator pattern in every block
    last = np.tile(np.arange(C) == C - 1, lines)  # the line's last value: the newline after it
    sep_word = np.where(last, U64(int.from_bytes(nl, "little")), U64(32))
    sep_len = np.where(last, len(nl), 1)
    # the values the small writer cannot take, all at once (a call's cost would be paid per block)
    small = np.concatenate([_is_small(x[i: i + B]) for i in range(0, N, B)])
    other = np.flatnonzero(~small)
    g_words, g_len = _general_words(x[other], sep_word[other % B], sep_len[other % B])
    tables = _small_tables(nl)
    sep_key = np.where(last, 10000, 0)  # which tail table: the space's or the newline's
    texts = [head]
    a = 0
    for i in range(0, N, B):
        n = min(B, N - i)
        b = int(np.searchsorted(other, i + n))
        mine = other[a:b] - i  # the block's other values
        first, second, length = _small_words(x[i: i + n], sep_key[:n], mine, tables)
        first[mine], second[mine], length[mine] = g_words[0, a:b], g_words[1, a:b], g_len[a:b]
        wide = [(mine[j], g_words[2 + k, a:b][j]) for k, j in enumerate(
            (np.flatnonzero(g_len[a:b] > 16), np.flatnonzero(g_len[a:b] > 24)))]
        texts.append(memoryview(_block_text(first, second, length, wide)))
        a = b
    return b"".join(texts)


_LINE_BLOCK = 8192
_ALL = U64(2**64 - 1)


def _is_small(x: np.ndarray) -> np.ndarray:
    """Which values :func:`_small_words` writes: decimals of at most 8 fraction digits in
    [1e-4, 1e4), or 0 (see :func:`_short_reprs` for why rint(|x| * 1e8) is then their
    shortest text)."""
    a = np.abs(x)
    with np.errstate(over="ignore", invalid="ignore"):
        ok = np.rint(a * 1e8) / 1e8 == a
    ok &= a < 1e4
    ok &= (a >= 1e-4) | (a == 0)
    return ok


@functools.lru_cache(maxsize=4)
def _small_tables(nl: bytes) -> tuple:
    """Tables of :func:`_small_words` over the 10,000 groups of 4 decimal digits k.

    - ``head[k]``: bytes 0-5 of a row, ``-`` then the integer part k's 4 digits with its
      leading zeros as ``-`` (0 as ``---0``) then ``.``; ``first[k]``: the column of its
      first digit (1-4), as uint64 (shift counts).
    - ``tail[s * 10000 + k]`` for s = 0 (a space follows) and 1 (the newline ``nl``): the
      digits of a last fraction group k without its trailing zeros (at least one: ``0``),
      then the separator; ``tail[20000 + k]``: all 4 digits (a group with more after it).
      ``tail_len``: their lengths. ``rest`` / ``rest_len``: ``tail`` for a second group,
      where k = 0 means no second group (the empty text).
    """
    k = np.arange(10000)
    digits = [(k // 1000) % 10, (k // 100) % 10, (k // 10) % 10, k % 10]
    n_int = np.maximum(np.floor(np.log10(np.maximum(k, 1))).astype(np.int64) + 1, 1)
    head = np.full(10000, U64(45) | (U64(46) << U64(40)))
    for lane in range(4):
        byte = np.where(lane >= 4 - n_int, 48 + digits[lane], 45).astype(np.uint64)
        head |= byte << U64(8 * (lane + 1))
    first = (5 - n_int).astype(np.uint64)
    tails, tail_lens = [], []
    for sep in (b" ", nl):
        texts = [((b"%04d" % v).rstrip(b"0") or b"0") + sep for v in range(10000)]
        tails.append(np.array([int.from_bytes(t, "little") for t in texts], np.uint64))
        tail_lens.append(np.array([len(t) for t in texts], np.int64))
    full = sum((48 + d).astype(np.uint64) << U64(8 * lane) for lane, d in enumerate(digits))
    tail = np.concatenate(tails + [full])
    tail_len = np.concatenate(tail_lens + [np.full(10000, 4, np.int64)])
    rest, rest_len = np.concatenate(tails), np.concatenate(tail_lens)
    rest[[0, 10000]], rest_len[[0, 10000]] = 0, 0
    return head, first, tail, tail_len, rest, rest_len


def _small_words(x: np.ndarray, sep_key: np.ndarray, skip: np.ndarray, tables: tuple) -> tuple:
    """The texts of decimals of at most 8 fraction digits in [1e-4, 1e4) or 0 and their
    separators, as words that start where the text starts.

    A value is ``w.f1f0`` in 4-digit groups. Its 16-byte row: bytes 0-5 ``head[w]`` (the
    integer part behind '-'s, then '.'), from byte 6 ``tail[...]`` (f1 and the separator
    when f0 = 0, else f1's 4 digits) and from byte 10 ``rest[f0]``; the text starts at
    ``first[w]`` (a column before that for a '-'), and the row's bytes after it are 0.
    When no value of the call has more than 4 fraction digits (most captures), f0 is
    never looked at. (Table gathers with ``out=`` cost half of those without, here.)
    x : (n,) float64; sep_key : (n,) int, 0 (a space follows) or 10000 (the newline);
    skip : indices of values that are not such decimals (their words are garbage)
    returns : first words, second words (n,) uint64 and text lengths (n,) int64
    """
    head, first_of, tail, tail_len, rest, rest_len = tables
    n = len(x)
    a = np.abs(x)
    a[skip] = 0.0  # (so that garbage cannot send the call the long way)
    whole = np.floor(a)
    f = a - whole  # (exact)
    f *= 1e8
    # the 8 fraction digits, rint(a * 1e8) - whole * 1e8 (see _short_reprs): |x| < 1e4 is
    # within 1.2e-12 of its decimal, so f is within 1.2e-4 of the digits before rint
    np.rint(f, out=f)
    w = whole.astype(np.intp)
    q = f / 1e4  # (exact where f is a multiple of 1e4)
    g1 = np.floor(q)
    lo, hi, length, start = (np.empty(n, np.uint64), np.empty(n, np.uint64), np.empty(n, np.int64),
                             np.empty(n, np.uint64))
    if np.array_equal(g1, q):  # at most 4 fraction digits: one group
        key = g1.astype(np.intp)
        key += sep_key
        tail.take(key, mode="clip", out=lo)
        tail_len.take(key, mode="clip", out=length)
        np.right_shift(lo, U64(16), out=hi)
    else:
        f -= g1 * 1e4  # f0, the last 4 digits (exact)
        f0 = f.astype(np.intp)
        key = g1.astype(np.intp)
        # f1 with the separator (sep_key) when f0 = 0, else its 4 digits (20000)
        key += sep_key + (f0 != 0) * (20000 - sep_key)
        f0 += sep_key
        tail.take(key, mode="clip", out=lo)
        tail_len.take(key, mode="clip", out=length)
        length += rest_len.take(f0, mode="clip")
        np.right_shift(lo, U64(16), out=hi)
        hi |= rest.take(f0, mode="clip") << U64(16)
    lo <<= U64(48)
    lo |= head.take(w, mode="clip")
    first_of.take(w, mode="clip", out=start)
    start -= x.view(U64) >> U64(63)  # a '-' one column before
    length += 6
    length -= start.view(np.int64)
    # the row's bytes from the text's first on: a right shift of the 16-byte row
    start <<= U64(3)
    first = lo >> start
    hi_part = hi << (U64(64) - start)  # (shifts by 64 give 0)
    first |= hi_part
    np.right_shift(hi, start, out=hi)
    return first, hi, length


def _keep(n: np.ndarray) -> np.ndarray:
    """Masks of the first n bytes of a word (n <= 0: none, n >= 8: all); n : int64 array."""
    return ~(_ALL << (np.maximum(n, 0).view(U64) << U64(3)))  # (shifts by 64 or more give 0)


def _or_item(words: np.ndarray, item: np.ndarray, at: np.ndarray) -> None:
    """OR texts of at most 8 bytes (``item``, little-endian, 0 after the text) into rows
    of words at byte offsets ``at``, in place.

    Word k holds bytes 8k..8k+7: the item lands in it shifted left by at - 8k bytes, or
    (starting in an earlier word) right by 8k - at. The shift counts wrap as uint64, and
    numpy shifts by 64 or more give 0, so each term vanishes where it does not apply.
    words : (K, n) uint64; item : (n,) uint64; at : (n,) int64 >= 0
    """
    if not len(at):
        return
    for k in range(int(at.min()) // 8, min(len(words), int(at.max()) // 8 + 2)):  # (the words it can reach)
        s = (at - 8 * k).view(U64) << U64(3)
        words[k] |= item << s
        words[k] |= item >> (U64(0) - s)


def _general_words(x: np.ndarray, sep_word: np.ndarray, sep_len: np.ndarray) -> tuple:
    """``repr`` of any finite float64 and its separator as words that start where the
    text starts: the texts of :func:`_shortest_block` (a mantissa range and an exponent
    range), cut into words and the exponent and separator put after the mantissa.

    x : (n,) float64; sep_word : (n,) uint64, the separator's bytes; sep_len : (n,) int
    returns : words (4, n) uint64 (bytes 0-7, 8-15, ..), 0 after the text and separator;
        lengths (n,) int64
    """
    words = np.zeros((4, len(x)), np.uint64)
    length = np.zeros(len(x), np.int64)
    for i in range(0, len(x), _BLOCK):  # cache-sized work
        p = _shortest_block(x[i: i + _BLOCK])
        pool = np.concatenate([p.pool, np.zeros(32, np.uint8)])  # (words read past a text's end)
        pw = _words(pool)
        n0, n1 = p.length[:, 0], p.length[:, 1]
        w = words[:, i: i + _BLOCK]
        for k in range(4):  # the mantissa (at most 24 bytes)
            w[k] = pw[p.start[:, 0] + 8 * k] & _keep(n0 - 8 * k)
        si = np.flatnonzero(n1)
        if si.size:  # the exponent ("e-05"), after the mantissa
            part = w[:, si]
            _or_item(part, pw[p.start[si, 1]] & _keep(n1[si]), n0[si])
            w[:, si] = part
        _or_item(w, sep_word[i: i + _BLOCK], n0 + n1)
        length[i: i + _BLOCK] = n0 + n1 + sep_len[i: i + _BLOCK]
    return words, length


def _block_writes(first: np.ndarray, second: np.ndarray, length: np.ndarray, wide: list) -> tuple:
    """Where to write texts given as words (each starting where its text starts, 0 after
    it) so that they end up back to back: the total length and a list of (byte offsets,
    words) to write in list order; the words within one item can be written in any order.

    A text's words after its first cover it to its end and overlap only the next text's
    first 8 bytes (it is at least 4 bytes long, as a repr and its separator are), and not
    each other: they come first. The first words, last, overlap each other. Each is
    completed with the next text's first bytes (>= 4 of them are right in that word as it
    stands, all that is needed), so that overlapping first words hold the same bytes, and
    they overwrite the other words' 0s after their texts; the last text's are past the end.
    first, second : (n,) uint64, each text's bytes 0-7 and 8-15 (``first`` is completed in
    place); length : (n,) int64 >= 4; wide : [(indices, words)] of words 2 and 3 of the
    texts longer than 16 and 24 bytes
    """
    n = len(first)
    pos = np.empty(n, np.int64)
    pos[0] = 0
    np.cumsum(length[:-1], out=pos[1:])
    two = np.flatnonzero(length > 8)
    writes = [(pos[two] + 8, second[two])] + [(pos[i] + 16 + 8 * k, words) for k, (i, words) in enumerate(wide)]
    after = np.empty(n, np.uint64)
    after[:-1] = first[1:]
    after[-1] = 0
    after <<= length.view(U64) << U64(3)
    first |= after
    writes.append((pos, first))
    return int(pos[-1] + length[-1]), writes


def _block_text(first: np.ndarray, second: np.ndarray, length: np.ndarray, wide: list) -> np.ndarray:
    """The texts of :func:`_block_writes` back to back: (sum(length),) uint8."""
    total, writes = _block_writes(first, second, length, wide)
    buf = np.empty(total + 32, np.uint8)  # (the last words' 0s land in the 32 bytes after)
    ow = _words(buf)
    for at, words in writes:
        ow[at] = words
    return buf[:total]


_WRITE_BLOCK = 8000  # (a block's arrays of 16 bytes a value stay under glibc's 128 KiB mmap threshold)
_ASCII0 = U64(0x3030303030303030)
_DASHES = U64(0x2D2D2D2D2D2D2D2D)
_C7F = U64(0x7F7F7F7F7F7F7F7F)


@functools.lru_cache(maxsize=1)
def _lane_tables():
    """Per 8-bit mask of the non-zero lanes of 8 digits (lane i -> bit i): how many digits
    from the first non-zero one on, and up to the last (1 for none); per n the lanes
    of the last n (``keep``)."""
    lead = np.ones(256, np.int64)
    last = np.ones(256, np.int64)
    for m in range(1, 256):
        lead[m] = 9 - (m & -m).bit_length()
        last[m] = m.bit_length()
    keep = np.zeros(9, np.uint64)
    for n in range(1, 9):
        keep[n] = (2**64 - 1) ^ ((1 << (8 * (8 - n))) - 1)
    return lead, last, keep


def _decimal_lanes(n: np.ndarray) -> np.ndarray:
    """(M,) uint64 < 10**8 -> their 8 decimal digits as lanes (values 0..9), lane 0 the most
    significant, in multiply-shift steps (each exact for these ranges)."""
    hi = (n * U64(109951163)) >> U64(40)  # n // 10**4 (109951163 / 2**40 is 1e-4 within 2e-13)
    x = n - hi * U64(10000)
    x <<= U64(32)
    x |= hi  # two 4-digit halves, the high one first
    q = ((x * U64(5243)) >> U64(19)) & U64(0x0000007F0000007F)  # each half // 100 (< 43699)
    x -= q * U64(100)
    x <<= U64(16)
    x |= q
    q = ((x * U64(103)) >> U64(10)) & U64(0x000F000F000F000F)  # each quarter // 10 (< 179)
    x -= q * U64(10)
    x <<= U64(8)
    x |= q
    return x


def _short_reprs(x: np.ndarray, rows: np.ndarray | None = None) -> tuple:
    """``repr`` of the values that are decimals of at most 8 fraction digits and 15 digits
    in all, in [1e-4, 1e7) or 0 (most of a capture), in 32-byte rows.

    Such a value's shortest text is the rounded ``D = rint(|x| * 1e8)`` itself when ``D /
    1e8 == |x|`` (one exact IEEE division, as ``float()`` reads ``D`` e-8): a decimal of at
    most 15 significant digits that reads back as x is the only one in x's rounding
    interval (those decimals lie >= 1e-15 |x| apart, the interval < 2.3e-16 |x| wide), so
    no shorter one exists, and ``repr`` in this range is ``[-]integer.fraction`` without
    exponent. Row i: lanes 0..7 the integer part's 8 digits (leading zeros as '-'), '.',
    the 8 fraction digits; text ``row[first:first + length]``.

    x : (n,) float64, finite; rows : (n, 4) uint64 to fill, or None
    returns : rows (n, 4) uint64, first (n,), length (n,), ok (n,) bool (False: not such a value)
    """
    n = len(x)
    lead_of, last_of, keep_of = _lane_tables()
    a = np.abs(x)
    with np.errstate(over="ignore", invalid="ignore"):  # (huge values: not ok)
        d = a * 1e8
        np.rint(d, out=d)
        ok = (d / 1e8 == a) & (a < 1e7) & ((a >= 1e-4) | (a == 0))
        whole = np.floor(a)  # = the decimal's integer part: it is >= 1e-8 from any other integer
        d -= whole * 1e8  # the 8 fraction digits, exact (all below 2**53)
    parts = np.zeros(2 * n, np.uint64)
    np.copyto(parts[:n], whole, casting="unsafe", where=ok)
    np.copyto(parts[n:], d, casting="unsafe", where=ok)
    lanes = _decimal_lanes(parts)
    m = lanes + _C7F
    m &= _HIGH  # 0x80 in each non-zero digit lane
    m >>= U64(7)
    m *= _COMPRESS_LOW
    m >>= U64(56)
    m = m.view(np.int64)
    n_int = lead_of[m[:n]]  # digits of the integer part (>= 1)
    n_frac = last_of[m[n:]]  # fraction digits without trailing zeros (>= 1: "1.0")
    lanes |= _ASCII0
    rows = np.empty((n, 4), np.uint64) if rows is None else rows
    rows[:, 0] = _DASHES
    keep = keep_of[n_int]
    rows[:, 1] = (lanes[:n] & keep) | (_DASHES & ~keep)  # a '-' always precedes the digits
    frac = lanes[n:]
    rows[:, 2] = (frac << U64(8)) | U64(0x2E)
    rows[:, 3] = frac >> U64(56)
    first = 16 - n_int - np.signbit(x)
    return rows, first, 17 + n_frac - first, ok


def _repr_block(x: np.ndarray, sep, sep_len, other: np.ndarray, o_text: np.ndarray, o_len: np.ndarray,
                rows: np.ndarray) -> tuple:
    """:func:`shortest_texts` of a block: the :func:`_short_reprs` rows, and for the values
    ``other`` (their indices in the block, ascending) the texts given, back to back.

    x : (n,) float64; sep : (n, 2) uint8 or None; sep_len : (n,) int; o_text : (S,) uint8;
    o_len : (len(other),) int; rows : (>= n, 4) uint64 scratch (one for all blocks: a
    block's would be mapped and faulted in anew each time)
    returns : text (S,) uint8 and the length of each value's text (n,) int64
    """
    rows, first, length, _ = _short_reprs(x, rows[: len(x)])
    pool = rows.view(np.uint8).reshape(-1)
    begin = np.arange(len(x), dtype=np.int64) * 32 + first
    if sep is not None:  # into the rows, after the texts (which end by column 25)
        end = begin + length
        pool[end] = sep[:, 0]
        pool[end + 1] = sep[:, 1]
        length = length + sep_len
    if len(other):
        begin[other] = len(pool) + np.cumsum(o_len) - o_len
        length[other] = o_len
        pool = np.concatenate([pool, o_text])
    return gather_ranges(pool, begin, length), length


def _is_short(x: np.ndarray) -> np.ndarray:
    """Which values :func:`_short_reprs` writes (its test alone)."""
    a = np.abs(x)
    with np.errstate(over="ignore", invalid="ignore"):
        return (np.rint(a * 1e8) / 1e8 == a) & (a < 1e7) & ((a >= 1e-4) | (a == 0))


def _general_texts(x: np.ndarray, sep: np.ndarray | None, sep_len: np.ndarray | None) -> tuple:
    """:func:`shortest_texts` by :func:`_shortest_block` alone (any value), a block at a time."""
    texts, lengths = [], []
    for i in range(0, len(x), _BLOCK):
        other = _shortest_block(x[i: i + _BLOCK])
        k = len(other.start)
        st = np.zeros((k, 3), np.int64)
        ln = np.zeros((k, 3), np.int64)
        st[:, :2], ln[:, :2] = other.start, other.length
        pool = other.pool
        if sep is not None:
            st[:, 2] = len(pool) + 2 * np.arange(k)
            ln[:, 2] = sep_len[i: i + _BLOCK]
            pool = np.concatenate([pool, sep[i: i + _BLOCK].ravel()])
        texts.append(gather_ranges(pool, st.ravel(), ln.ravel()))
        lengths.append(ln.sum(axis=1))
    if not texts:
        return np.zeros(0, np.uint8), np.zeros(0, np.int64)
    return np.concatenate(texts), np.concatenate(lengths)


def _shortest_block(x: np.ndarray) -> Pieces:
    """``repr(v)`` of every finite float64, as :class:`Pieces`.

    Each value gets a 23-byte row: the digits of one integer S right-aligned behind two
    '0's, with a dot put in before the last f of them, so that a text is one contiguous
    range of its row: ``28.0191`` (S = 280191, f = 4), ``0.0125`` (S = 125, f = 4: the
    leading '0's are the row's), ``1250.0`` (S = 12500, f = 1), ``1.2345`` of
    ``1.2345e-05`` (f = 4; the exponent is a second range, from 5-byte rows after the
    value rows) and ``1`` of ``1e+16`` (f = 0: no dot). A '-' goes before the range.
    """
    N = len(x)
    a = np.abs(x)
    zero = a == 0
    D, q, nd, ok = _shortest_digits(np.where(zero, 1.0, a))
    ok &= ~zero
    nd = np.where(ok, nd, 1)
    x10 = q + nd - 1  # the exponent of scientific notation
    sci = ok & ((x10 < -4) | (x10 >= 16))
    whole = ok & ~sci & (q >= 0)  # 1250.0: the digits of 12500, one after the dot
    S = np.where(whole, D * _POW10_I[np.clip(q + 1, 0, 18)], np.where(ok, D, 0))  # zero: "0.0"
    f = np.where(sci, nd - 1, np.where(whole, 1, np.where(ok, -q, 1)))  # digits after the dot
    n_int = np.maximum(np.where(whole, nd + q + 1, np.where(ok, nd, 1)) - f, 1)  # before it (0.0125: the '0')
    dot = 22 - f  # the dot's column
    text = np.full((N, 22), 48, np.uint8)
    text[:, 2:] = digits_text(S)
    before = np.empty((N, 23), np.uint8)
    before[:, :22], before[:, 22] = text, 48
    after = np.empty((N, 23), np.uint8)
    after[:, 1:], after[:, 0] = text, 48
    # the digits after the dot move right one column (uint8 arithmetic wraps: exact)
    rows = after + (before - after) * _BEFORE_DOT[dot]
    rows[np.arange(N), dot] = 46
    negative = np.signbit(x)
    lead = dot - n_int  # the text's first column (without the sign)
    rows[np.flatnonzero(negative), lead[negative] - 1] = 45
    start = np.zeros((N, 2), np.int64)
    length = np.zeros((N, 2), np.int64)
    start[:, 0] = np.arange(N, dtype=np.int64) * 23 + lead - negative
    length[:, 0] = negative + n_int + np.where(f > 0, 1 + f, 0)  # "1e-05": no dot
    # Exponents "e-05" / "e+123", right-aligned in 5-byte rows after the value rows.
    si = np.flatnonzero(sci)
    ex = np.abs(x10[si])
    three = ex >= 100
    sign_char = np.where(x10[si] < 0, 45, 43)
    exp_rows = np.stack([np.where(three, 101, 0), np.where(three, sign_char, 101),
                         np.where(three, 48 + ex // 100, sign_char), 48 + (ex // 10) % 10, 48 + ex % 10],
                        axis=1).astype(np.uint8)
    e0 = rows.size
    start[si, 1] = e0 + np.arange(len(si), dtype=np.int64) * 5 + ~three
    length[si, 1] = 4 + three
    pool = np.concatenate([rows.ravel(), exp_rows.ravel()])
    slow = np.flatnonzero(~ok & ~zero)
    if slow.size:  # outside the fast range: Python's repr, appended to the pool
        texts = [repr(v).encode() for v in x[slow].tolist()]
        lens = np.array([len(t) for t in texts], np.int64)
        start[slow, 0] = len(pool) + np.cumsum(lens) - lens
        length[slow, 0] = lens
        length[slow, 1] = 0
        pool = np.concatenate([pool, np.frombuffer(b"".join(texts), np.uint8)])
    return Pieces(pool, start, length)


def shortest_strings(x) -> list[str]:
    """``[repr(v) for v in x]`` through :func:`shortest_pieces` (for tests and small uses)."""
    pieces = shortest_pieces(np.asarray(x, np.float64).ravel())
    raw = pieces.text().tobytes().decode("ascii")
    ends = np.cumsum(pieces.lengths)
    return [raw[e - n: e] for e, n in zip(ends.tolist(), pieces.lengths.tolist())]
