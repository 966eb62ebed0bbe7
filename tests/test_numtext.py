"""Vectorised decimal text <-> float64: bit for bit as Python's own float() and repr()."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from retarget import numtext

U64 = np.uint64

PLAIN = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")


def _bits(x) -> np.ndarray:
    return np.asarray(x, np.float64).view(np.int64)


def _parse(tokens: list[str]):
    data = " ".join(tokens).encode("utf-8")
    lengths = np.array([len(t.encode("utf-8")) for t in tokens])
    starts = np.cumsum(lengths + 1) - lengths - 1 + numtext.PAD
    return numtext.parse_decimals(numtext.padded(data), starts, lengths)


def _values(rng) -> dict[str, np.ndarray]:
    raw = rng.integers(0, 2**63, 40_000, dtype=np.int64).view(np.float64)
    p2 = 2.0 ** np.arange(-60, 70)
    p10 = 10.0 ** np.arange(-30, 25)
    edges = np.concatenate([p2, p10])
    return {
        "angles": rng.normal(size=40_000) * 50,
        "cmu-like": np.round(rng.normal(size=20_000) * 50, 4),
        "integers": rng.integers(-10**6, 10**6, 10_000).astype(float),
        "log-uniform": 10.0 ** rng.uniform(-45, 20, 40_000) * rng.choice([-1, 1], 40_000),
        "any bits": raw[np.isfinite(raw)],
        "edges": np.concatenate([edges, np.nextafter(edges, 0), np.nextafter(edges, np.inf), -edges,
                                 [0.0, -0.0, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308]]),
    }


@pytest.mark.parametrize("kind", ["angles", "cmu-like", "integers", "log-uniform", "any bits", "edges"])
def test_shortest_text_is_repr(kind, rng):
    x = _values(rng)[kind]
    assert numtext.shortest_strings(x) == [repr(v) for v in x.tolist()]


@pytest.mark.parametrize("fmt", ["{!r}", "{:.17g}", "{:g}", "{:.6e}", "{:.20f}", "{:.25g}", "{:.3e}"])
def test_parse_is_float(fmt, rng):
    x = np.concatenate([_values(rng)["angles"][:20_000], _values(rng)["log-uniform"][:20_000]])
    tokens = [fmt.format(v) for v in x.tolist()]
    values, plain = _parse(tokens)
    assert plain.all()
    assert np.array_equal(_bits(values), _bits([float(t) for t in tokens]))


def test_parse_takes_exactly_plain_decimals(rng):
    # Hostile tokens from the characters a decimal uses, and ones float() takes but a
    # plain decimal is not (the caller's slower reader decides those).
    chars = list("0123456789.eE+-")
    tokens = ["".join(rng.choice(chars, rng.integers(1, 14))) for _ in range(20_000)]
    tokens += ["1_000", "inf", "nan", "-Infinity", "\u0661\u0662", "\u00b2", "0x10", " 1", "1e", ".", "-.5", "5.",
               "9" * 19, "9" * 20, "1" * 40, "0." + "0" * 30 + "1", "1e-400", "1e400", "-0", "+.5e-3"]
    values, plain = _parse(tokens)
    for tok, v, ok in zip(tokens, values.tolist(), plain.tolist()):
        assert ok == bool(PLAIN.fullmatch(tok)), tok
        if ok:
            assert _bits(v) == _bits(float(tok)), tok


def test_long_and_extreme_mantissas_are_exact():
    tokens = ["18446744073709551615", "18446744073709551616", "9007199254740993", "9007199254740992.5",
              "0.1000000000000000055511151231257827021181583404541015625", "2.2250738585072011e-308",
              "4.9e-324", "1.7976931348623159e308", "123456789012345678901234e-20", "7.62852e-016"]
    values, plain = _parse(tokens)
    assert plain.all()
    assert np.array_equal(_bits(values), _bits([float(t) for t in tokens]))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=40))
def test_round_trip_property(xs):
    texts = numtext.shortest_strings(xs)
    assert texts == [repr(float(v)) for v in xs]
    back, plain = _parse(texts)
    assert plain.all() and np.array_equal(_bits(back), _bits(xs))


def test_gather_ranges_and_digits():
    pool = np.frombuffer(b"hello world", np.uint8)
    got = numtext.gather_ranges(pool, [6, 5, 0, 3], [5, 1, 5, 0])
    assert got.tobytes() == b"world hello"
    d = np.array([0, 7, 10, 9999, 10000, 123456789012345678])
    rows = numtext.digits_text(d)
    assert [r.tobytes().decode().lstrip("0") or "0" for r in rows] == [str(v) for v in d]
    assert numtext.digit_count(d).tolist() == [len(str(v)) for v in d]


def test_parse_nine_byte_and_short_exponent_tokens(rng):
    # The paths for "-0.395121" (a sign and 8 bytes) and C's "3.64024e-015" (a short
    # mantissa and exponent), with hostile near-misses of both shapes.
    n = 20_000
    mant = [f"{v:.{k}f}" for v, k in zip((rng.normal(size=n) * 10.0 ** rng.integers(-3, 6, n)).tolist(),
                                          rng.integers(0, 8, n).tolist())]
    exps = [f"{'eE'[k % 2]}{rng.choice(['', '-', '+'])}{e:0{w}d}" for k, e, w in
            zip(rng.integers(0, 2, n).tolist(), rng.integers(0, 330, n).tolist(), rng.integers(1, 6, n).tolist())]
    tokens = [m[:9] for m in mant] + [m[:9] + e for m, e in zip(mant, exps)]
    tokens += ["--1.234567", "+-1e5", "1e--5", "1e5e5", "1e5.5", "-.5e-3", ".e5", "1.e5", "-0.0e-0", "+0e+0",
               "1e-400", "9e308", "1e22", "1e23", "123456789e-30", "-12345678e-330", "4.9e-324", "-1.2345678",
               "12345678.", "-1234567.", "1e0000007", "1e00000007", "-9.9999999e-9", "e-015", "1e", "1e+", "-"]
    values, plain = _parse(tokens)
    for tok, v, ok in zip(tokens, values.tolist(), plain.tolist()):
        assert ok == bool(PLAIN.fullmatch(tok)), tok
        if ok:
            assert _bits(v) == _bits(float(tok)), tok


def test_shortest_text_of_short_decimals_and_ties(rng):
    # values a file or a solver's snap holds: few digits (one multiple of 100 in the
    # rounding interval), halfway cases, powers of ten, the largest fast-range values
    x = rng.normal(size=30_000) * 10.0 ** rng.integers(-8, 12, 30_000)
    short = np.concatenate([np.round(x[i::10], i) for i in range(10)])
    ties = np.array([0.5, 2.5, 1e15 + 0.5, 2.0**53, 2.0**53 + 2, 9007199254740993.0, 1e16, 9.999999999999998e15,
                     123456.0, 0.1, 0.3, 1 / 3, 5e-324, -0.0, 1e-5, 1e-4, 0.000123, 1e22, 1e23])
    v = np.concatenate([short, -short, ties, np.nextafter(ties, np.inf), np.nextafter(ties, -np.inf)])
    assert numtext.shortest_strings(v) == [repr(f) for f in v.tolist()]


def test_preimage_of_any_memory_order_with_operands(rng):
    # a target cut from a bigger array (Fortran order), and a forward map with an operand
    rad = np.deg2rad(rng.normal(size=(400, 30)) * 90)[:, ::3].T
    deg = numtext.preimage(np.deg2rad, rad, np.rad2deg(rad))
    assert deg.shape == rad.shape and np.array_equal(np.deg2rad(deg), rad)
    base = rng.normal(size=rad.shape) * 100
    got = numtext.preimage(np.subtract, rad, base + rad, args=(base,))
    for c, b, t in zip(got.ravel().tolist(), base.ravel().tolist(), rad.ravel().tolist()):
        # the reference: the first hit of the same walk, one value at a time
        want, g = b + t, b + t
        for direction in (np.inf, -np.inf):
            cand = g
            for _ in range(4):
                if want - b == t:
                    break
                cand = float(np.nextafter(cand, direction))
                if cand - b == t:
                    want = cand
        assert c == want


PLAIN_BYTES = re.compile(rb"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")


@pytest.mark.parametrize("apart", [False, True])
def test_parse_ending_is_float(apart, rng):
    # parse_decimals_ending: the word reader that ends at each token's end ("-17.3198",
    # "0", "5."), the '-' + 8 bytes path and the copied-out rest, on an unpadded buffer,
    # with the lengths given or the tokens one separator apart; hostile bytes included
    chars = list(b"0123456789.-+,/e") + [0x7F, 0xC3, 0xFF]
    tokens = [bytes(rng.choice(chars, rng.integers(1, 12)).tolist()) for _ in range(20_000)]
    x = rng.normal(size=20_000) * 10.0 ** rng.integers(-2, 6, 20_000)
    tokens += [f"{v:.{k}f}".encode() for v, k in zip(x.tolist(), rng.integers(0, 8, 20_000).tolist())]
    tokens += [b"-", b".", b"-.", b"5.", b".5", b"-.5", b"+5", b"--5", b"-+5", b"5-", b"1,5", b"1/5", b"00000000",
               b"-00000000", b"000000000", b"-0", b"12345678", b"-12345678", b"-1234.678", b"--1234.56",
               b"-123.4567", b"123456789", b"1e5", b"-0.395121", b"\xc3\xa9"]
    data = b"HEADER:\n" + b" ".join(tokens) + b"\n"  # the header: the words before the first token
    lengths = np.array([len(t) for t in tokens])
    ends = 8 + np.cumsum(lengths + 1) - 1
    buf = np.frombuffer(data, np.uint8)
    values, plain = numtext.parse_decimals_ending(buf, ends.astype(np.int32), None if apart else lengths, first=8)
    for tok, v, ok in zip(tokens, values.tolist(), plain.tolist()):
        assert ok == bool(PLAIN_BYTES.fullmatch(tok)), tok
        assert _bits(v) == _bits(float(tok)) if ok else v == 0, tok


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_shortest_lines_are_repr(newline, rng):
    # frame lines of mostly short decimals (the 8-digit writer) with 17-digit values,
    # zeros, the range edges and values the fast test must refuse, in blocks of either kind
    x = rng.normal(size=(900, 37)) * 10.0 ** rng.integers(-5, 9, (900, 37))
    for k in range(10):
        x[:, k::10] = np.round(x[:, k::10], k)
    x[::7] = rng.normal(size=x[::7].shape) * 50  # whole lines of 17-digit values
    edges = np.array([0.0, -0.0, 1e-4, 9.999999999999999e-05, 1e7, 9999999.99999999, 9999999.999999998, 1e-8,
                      0.00010001, 1.0, 10.0, 0.5, 1e15, 5e-324, 1e300, -123.456, 99999999.0, 0.1 + 0.2])
    x.ravel()[: 3 * len(edges)] = np.concatenate([edges, np.nextafter(edges, np.inf), np.nextafter(edges, -np.inf)])
    want = "".join(" ".join(repr(v) for v in row) + newline for row in x.tolist())
    assert numtext.shortest_lines(x, newline).decode() == want
    assert numtext.shortest_strings(x.ravel()) == [repr(v) for v in x.ravel().tolist()]
    y = rng.normal(size=(500, 40)) * 50  # blocks of 17-digit values only: the general writer alone
    y[3, 5] = 0.25
    assert numtext.shortest_lines(y, newline).decode() == "".join(" ".join(map(repr, r)) + newline for r in y.tolist())


def _lines_repr(x: np.ndarray, newline: str) -> str:
    return "".join(" ".join(map(repr, row)) + newline for row in x.tolist())


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_shortest_lines_of_every_small_decimal_group(newline, rng):
    # the small writer's tables: every integer part 0..9999 and every group of 4 fraction
    # digits, in blocks of at most 4 fraction digits (one group) and of 5-8 (two groups),
    # with both signs, the range's edges and a few values of every other kind between them
    k = np.arange(10_000)
    four = np.stack([k + rng.integers(0, 10_000, k.size) / 1e4, rng.integers(0, 10_000, k.size) + k / 1e4,
                     -(k / 1e4), k.astype(float)], axis=1)
    eight = np.stack([k + rng.integers(0, 10**8, k.size) / 1e8, -(k / 1e8 + rng.integers(0, 9999, k.size)),
                      np.round(rng.normal(size=k.size) * 100, 6), k / 1e8 + 1.0], axis=1)
    edges = np.array([0.0, -0.0, 1e-4, -1e-4, 9.999999999999999e-05, 0.00010001, 9999.9999, -9999.99999999,
                      1e4, 9999.999999999998, 1e-8, 1e-5, 0.5, 1234.5678, 0.1 + 0.2, 1 / 3, 2.0**-20, 1e300,
                      -5e-324, 1e16, 123456789012345.6, 1.0000000000000002])
    for x in (four, eight):
        x = x.reshape(-1, 40).copy()
        x[5, :] = rng.normal(size=40) * 50  # a line of 17-digit values
        x[7, : len(edges)] = edges
        x[9, : len(edges)] = np.nextafter(edges, np.inf)
        assert numtext.shortest_lines(x, newline).decode() == _lines_repr(x, newline)
    one = np.array([[1.5], [-0.0], [1e-5], [2.0**70]])  # one value a line: every value is a line's last
    assert numtext.shortest_lines(one, newline, b"HEAD\n").decode() == "HEAD\n" + _lines_repr(one, newline)
    assert numtext.shortest_lines(np.zeros((0, 3)), newline, b"HEAD\n") == b"HEAD\n"  # no frames
    with pytest.raises(ValueError, match="newline must be 1 or 2 bytes"):
        numtext.shortest_lines(one, newline * 2 + " ")


def test_written_words_hold_the_same_bytes_whatever_the_order(rng):
    # the words of a block, written one by one in a random order within each group of
    # _block_writes (numpy promises no order for its own scatter), give the texts back to back
    for _ in range(20):
        n = int(rng.integers(1, 60))
        length = rng.integers(4, 27, n)
        length[rng.random(n) < 0.5] = 4  # many of the shortest texts, whose first words overlap most
        texts = [bytes(rng.integers(33, 127, m).astype(np.uint8)) for m in length.tolist()]
        rows = np.zeros((n, 4), np.uint64)
        for i, t in enumerate(texts):
            rows[i] = np.frombuffer(t.ljust(32, b"\0"), "<u8")
        wide = [(np.flatnonzero(length > 16 + 8 * k), rows[length > 16 + 8 * k, 2 + k]) for k in range(2)]
        total, writes = numtext._block_writes(rows[:, 0].copy(), rows[:, 1].copy(), length.astype(np.int64), wide)
        out = np.zeros(total + 32, np.uint8)
        for at, words in writes:
            for j in rng.permutation(len(at)).tolist():
                out[at[j]: at[j] + 8] = np.frombuffer(words[j].tobytes(), np.uint8)
        assert total == sum(map(len, texts))
        assert out[:total].tobytes() == b"".join(texts)


def test_general_words_are_repr_with_the_separator(rng):
    # every layout of the general writer: 17 digits, exponents of 2 and 3 digits, whole
    # numbers ("1250.0"), "0.000123", subnormals (Python's repr), huge and tiny
    x = np.concatenate([rng.normal(size=3000) * 10.0 ** rng.integers(-320, 300, 3000), rng.normal(size=500) * 50,
                        [1250.0, 1e16, 1e22, 9007199254740993.0, 1.2345e-5, 5e-324, -2.2250738585072014e-308,
                         1.7976931348623157e308, 0.000123, 123456789012345.67, 0.0]])
    sep = np.where(np.arange(len(x)) % 3 == 0, U64(0x0A0D), U64(32))
    sep_len = np.where(np.arange(len(x)) % 3 == 0, 2, 1)
    words, length = numtext._general_words(x, sep, sep_len)
    texts = [w.tobytes()[:n] for w, n in zip(words.T, length.tolist())]
    assert texts == [(repr(v) + ("\r\n" if i % 3 == 0 else " ")).encode() for i, v in enumerate(x.tolist())]
