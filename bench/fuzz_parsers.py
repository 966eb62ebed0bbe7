"""Parser fuzz: mutated real ASF/AMC/BVH files through read_asf / read_amc / read_bvh, each in a time limit.

Every case is a real CMU file (an AMC or a BVH cut to a few hundred frames, or blown up
to tens of thousands; the BVH is ../bvh/01_01.bvh beside CMU_DIR) with one to four
random mutations: lines deleted, duplicated, swapped or
cut; tokens replaced by hostile ones (5,000-digit numbers, '²', Arabic-Indic digits,
nan, 1e999, megabyte tokens); bytes inserted (NUL, invalid UTF-8, lone CR, form feed);
line endings flipped; skeletons grown thousands of bones deep or wide. Each case runs in
a worker process with an address-space limit, and is classed

    ok        the reader returned a result (a BVH of up to 20,000 frames: one that also
              writes and reads back to the same values, else it counts as a crash; the
              time limit is the reader's, the write check is not in it)
    error     it raised the project's ParseError (one line naming file:line, at most
              2,000 characters: a quoted token is cut to 80, a list of valid names to 40)
    crash     any other exception (a bug)
    hang      it used more CPU time than the limit (on this shared machine wall time
              is not the reader's: a worker is killed only after --wall-factor (3) times
              the limit in wall time)
    memory    MemoryError, or the worker died for lack of memory

Goal (issue 18): 0 crash, 0 hang, 0 memory.

Usage: python bench/fuzz_parsers.py [--cases 10000] [--seed 1] [--timeout 5] [--memory-mb 3072]
                                    [--jobs 1] [--wall-factor 3] [CMU_DIR]

``--jobs N`` runs N workers side by side (each case still in its own limits; the
classes do not depend on N).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import queue
import random
import resource
import sys
import tempfile
import threading
import time
import traceback
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TOKENS = ["", "0", "-0", "1e-016", "nan", "inf", "-1e999", "1e999", "²", "١٢", "１", "1_000", "x", "(", ")",
          ":", "#", "root", "lfemur", "begin", "end", ":bonedata", ":hierarchy", "dof", "limits", "axis",
          "9" * 5000, "1" * 4301, "1." + "0" * 400, "x" * 1_000_000, "\t", "\r", "\x0c", "\u2028", "rx ry rz",
          "(-inf inf)", "-", "+", ".", "{", "}", "ROOT", "JOINT", "End", "Site", "OFFSET", "CHANNELS", "6", "0",
          "Xrotation", "Zposition", "MOTION", "Frames:", "Frame", "Time:", "Hips"]
BYTES = [b"\x00", b"\xff\xfe", b"\xc3", b"\r", b"\t", b"\x0c", b"\xe2\x80\xa8", b" ", b"#", b"\n\n", b"\xef\xbb\xbf"]


# ----------------------------------------------------------------------------- cases
def _lines(data: bytes) -> list[bytes]:
    return data.splitlines(keepends=True)


def _grow_skeleton(asf: bytes, rng: random.Random) -> bytes:
    """An ASF with thousands of extra bones, as one chain or all children of one bone."""
    n = rng.choice([1000, 5000, 12000, 19000, 25000])
    wide = rng.random() < 0.5
    text = asf.decode()
    head, rest = text.split(":hierarchy", 1)
    block = "".join(f"  begin\n    id {1000 + i}\n    name x{i}\n    direction 0 1 0\n    length 1\n"
                    f"    axis 0 0 0 XYZ\n    dof rx ry rz\n    limits (-180 180)\n           (-180 180)\n"
                    f"           (-180 180)\n  end\n" for i in range(n))
    rows = (["    lowerback " + " ".join(f"x{i}" for i in range(n))] if wide else
            ["    lowerback x0"] + [f"    x{i} x{i + 1}" for i in range(n - 1)])
    body, end = rest.rsplit("end", 1)
    return (head + block + ":hierarchy" + body + "\n".join(rows) + "\n  end" + end).encode()


def _grow_clip(amc: bytes, rng: random.Random) -> bytes:
    """An AMC repeated to tens of thousands of frames (consecutively numbered)."""
    text = amc.decode()
    nl = "\r\n" if "\r\n" in text else "\n"
    lines = text.split(nl)
    first = next(i for i, l in enumerate(lines) if l.strip().isdigit())
    header, body = lines[:first], [l for l in lines[first:] if l]
    per = next(i for i, l in enumerate(body[1:], 1) if l.strip().isdigit())
    frames = [body[i + 1: i + per] for i in range(0, len(body) - per + 1, per)]
    target = rng.choice([5000, 20000, 60000, 100000])
    out = header[:]
    for t in range(target):
        out.append(str(t + 1))
        out += frames[t % len(frames)]
    return (nl.join(out) + nl).encode()


def _cut_bvh(bvh: bytes, frames: int) -> bytes:
    """A BVH's HIERARCHY and its first ``frames`` frames, ``Frames:`` set to match."""
    head, motion = bvh.split(b"MOTION", 1)
    lines = _lines(motion)  # "\n", "Frames: N", "Frame Time: t", frame lines
    at = next(i for i, l in enumerate(lines) if l.strip().startswith(b"Frames:"))
    rows = lines[at + 2:]
    if frames > len(rows):  # blown up: the frames repeated
        rows = [rows[i % len(rows)] for i in range(frames)]
    nl = b"\r\n" if lines[at].endswith(b"\r\n") else b"\n"
    frames_line = b"Frames: %d" % frames + nl
    return head + b"MOTION" + b"".join(lines[:at]) + frames_line + lines[at + 1] + b"".join(rows[:frames])


def mutate(data: bytes, rng: random.Random, kind: str) -> tuple[bytes, list[str]]:
    """One to four mutations of a file; returns the bytes and what was done."""
    done = []
    if rng.random() < 0.04:
        grow = {"asf": _grow_skeleton, "amc": _grow_clip,
                "bvh": lambda d, r: _cut_bvh(d, r.choice([5000, 20000, 60000, 100000]))}[kind]
        data = grow(data, rng)
        done.append("grow")
    lines = _lines(data)
    for _ in range(rng.randint(1, 4)):
        if not lines:
            break
        op = rng.choice(["delete", "duplicate", "swap", "token", "token", "token", "cut", "bytes", "newline",
                         "blank"])
        i = rng.randrange(len(lines))
        if op == "delete":
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "swap":
            j = rng.randrange(len(lines))
            lines[i], lines[j] = lines[j], lines[i]
        elif op == "token":
            parts = lines[i].split(b" ")
            k = rng.randrange(len(parts))
            parts[k] = rng.choice(TOKENS).encode("utf-8")
            lines[i] = b" ".join(parts)
        elif op == "cut":
            lines = lines[:i] + [lines[i][: rng.randint(0, len(lines[i]))]]
        elif op == "bytes":
            k = rng.randint(0, len(lines[i]))
            lines[i] = lines[i][:k] + rng.choice(BYTES) + lines[i][k:]
        elif op == "newline":
            lines = [l.replace(b"\r\n", b"\n") if b"\r\n" in l else l.replace(b"\n", b"\r\n") for l in lines]
        else:
            lines.insert(i, rng.choice([b"\n", b"   \n", b"# comment\n", b"\r\n"]))
        done.append(op)
    return b"".join(lines), done


def _kind(pick: float, have_bvh: bool) -> str:
    """The format of a case from its first random draw: 40% ASF, 40% AMC, 20% BVH."""
    return "asf" if pick < 0.4 else "bvh" if pick >= 0.8 and have_bvh else "amc"


def case_kind(index: int, seed: int, have_bvh: bool) -> str:
    """The format of case ``index`` (as :func:`build_case` draws it)."""
    return _kind(random.Random(seed * 1_000_003 + index).random(), have_bvh)


def build_case(index: int, seed: int, originals: dict) -> tuple[str, bytes, str, list[str]]:
    """Case ``index``: (kind, bytes, subject skeleton name, mutations), deterministic."""
    rng = random.Random(seed * 1_000_003 + index)
    kind = _kind(rng.random(), bool(originals["bvh"]))
    if kind == "asf":
        name = rng.choice(originals["asf"])
        data, done = mutate(originals[name], rng, "asf")
        return "asf", data, name, [name] + done
    if kind == "bvh":
        name = rng.choice(originals["bvh"])
        data, done = mutate(_cut_bvh(originals[name], rng.choice([5, 40, 300])), rng, "bvh")
        return "bvh", data, "", [name] + done
    name = rng.choice(originals["amc"])
    lines = _lines(originals[name])
    keep = rng.choice([40, 150, 600])  # a few frames: fast cases, every part of the format still there
    data, done = mutate(b"".join(lines[: 3 + 30 * keep]), rng, "amc")
    return "amc", data, name[:2] + ".asf", [name] + done


# ----------------------------------------------------------------------------- worker
#: frames at most of a BVH clip that is also written and read back (the writer's check)
ROUND_TRIP_FRAMES = 20_000


def _worker(conn, cmu: str, seed: int, memory_mb: int) -> None:
    limit = memory_mb * 2**20
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    import warnings

    import numpy as np

    from retarget.acclaim import read_amc, read_asf
    from retarget.bvh import format_bvh, parse_bvh, read_bvh
    from retarget.errors import ParseError

    warnings.simplefilter("ignore")
    originals = _originals(Path(cmu))
    skeletons = {n: read_asf(Path(cmu) / n) for n in originals["asf"]}
    tmp = Path(tempfile.mkdtemp(prefix="fuzz_"))
    while True:
        index = conn.recv()
        if index is None:
            return
        kind, data, subject, done = build_case(index, seed, originals)
        path = tmp / f"case.{kind}"
        path.write_bytes(data)
        t = time.process_time()
        read_seconds = None
        try:
            result, detail = "ok", ""
            if kind == "asf":
                read_asf(path)
            elif kind == "bvh":
                sk, motion = read_bvh(path)
                read_seconds = time.process_time() - t
                # what it read writes (fresh, not from the file's text) and reads back the same;
                # a writer check, so on clips up to ROUND_TRIP_FRAMES and not in the reader's time
                if motion.n_frames <= ROUND_TRIP_FRAMES:
                    sk2, back = parse_bvh(format_bvh(sk, motion.with_changes(source=None)))
                    if not (sk2.names == sk.names and np.array_equal(back.angles, motion.angles)
                            and np.array_equal(back.root, motion.root) and back.fps == motion.fps):
                        result, detail = "crash", "read(write(x)) != x"
            else:
                read_amc(path, skeletons[subject])
        except ParseError as e:
            result, detail = "error", str(e)
            if "\n" in detail or len(detail) > 2000:  # one line; quotes are cut to 80 characters
                result, detail = "crash", "ParseError message not one short line: " + detail[:200]
        except MemoryError:
            result, detail = "memory", "MemoryError"
        except Exception:  # a crash is what this bench counts: report it, keep going
            result, detail = "crash", traceback.format_exc(limit=3)[-600:]
        seconds = time.process_time() - t if read_seconds is None else read_seconds
        conn.send((index, result, detail, seconds, done, len(data)))


def _originals(cmu: Path) -> dict:
    out = {"asf": sorted(p.name for p in cmu.glob("*.asf")), "amc": sorted(p.name for p in cmu.glob("*.amc")),
           "bvh": sorted(p.name for p in (cmu.parent / "bvh").glob("*.bvh"))}
    for n in out["asf"] + out["amc"]:
        out[n] = (cmu / n).read_bytes()
    for n in out["bvh"]:
        out[n] = (cmu.parent / "bvh" / n).read_bytes()
    return out


class Runner:
    """One worker process; killed and replaced when a case overruns the time limit."""

    def __init__(self, cmu, seed, memory_mb):
        self.args = (cmu, seed, memory_mb)
        self.ctx = mp.get_context("fork")
        self._start()

    def _start(self):
        self.fresh = True
        self.conn, child = self.ctx.Pipe()
        self.proc = self.ctx.Process(target=_worker, args=(child, *self.args), daemon=True)
        self.proc.start()

    def run(self, index, timeout, wall_factor=3.0):
        self.conn.send(index)
        if self.conn.poll(wall_factor * timeout + (60 if self.fresh else 0)):  # a new worker also loads the package
            self.fresh = False
            try:
                got = self.conn.recv()
            except EOFError:
                got = None
            if got is not None:
                if got[1] in ("ok", "error") and got[3] > timeout:
                    return got[0], "hang", f"{got[3]:.1f} s CPU ({got[1]})", got[3], got[4], got[5]
                return got
        died = not self.proc.is_alive()
        code = self.proc.exitcode
        self.proc.kill()
        self.proc.join()
        self._start()
        if died:  # the address-space limit ends a worker that allocates without bound
            return index, "memory", f"worker died (exit code {code})", None, None, None
        return index, "hang", f"over {wall_factor * timeout:g} s wall", None, None, None

    def close(self):
        self.conn.send(None)
        self.proc.join(5)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cmu", nargs="?", default=str(Path(__file__).resolve().parents[2] / "shared" / "data" / "cmu"))
    ap.add_argument("--cases", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=5.0, help="seconds per case")
    ap.add_argument("--memory-mb", type=int, default=3072, help="address-space limit of the worker")
    ap.add_argument("--jobs", type=int, default=1, help="workers side by side")
    ap.add_argument("--wall-factor", type=float, default=3.0,
                    help="a worker is killed after this many times --timeout in wall time")
    a = ap.parse_args()
    runners = [Runner(a.cmu, a.seed, a.memory_mb) for _ in range(max(1, a.jobs))]
    results = queue.Queue()

    def work(k):
        for i in range(k, a.cases, len(runners)):
            results.put(runners[k].run(i, a.timeout, a.wall_factor))

    threads = [threading.Thread(target=work, args=(k,), daemon=True) for k in range(len(runners))]
    for t in threads:
        t.start()
    counts = Counter()
    per_kind = Counter()
    have_bvh = bool(_originals(Path(a.cmu))["bvh"])
    examples: dict[str, list] = {}
    slowest = (0.0, None)
    t0 = time.perf_counter()
    for i in range(a.cases):
        index, result, detail, seconds, done, size = results.get()
        counts[result] += 1
        per_kind[case_kind(index, a.seed, have_bvh), result] += 1
        if result in ("crash", "hang", "memory") and len(examples.setdefault(result, [])) < 5:
            examples[result].append((index, build_case(index, a.seed, _originals(Path(a.cmu)))[3], detail))
        if seconds is not None and seconds > slowest[0]:
            slowest = (seconds, (index, done, size))
        if (i + 1) % 1000 == 0:
            print(f"  {i + 1:6d} cases  {dict(counts)}  ({time.perf_counter() - t0:.0f} s)", flush=True)
    for t in threads:
        t.join()
    for r in runners:
        r.close()
    print(f"{a.cases} cases (seed {a.seed}, {a.timeout:g} s and {a.memory_mb} MB per case) in "
          f"{time.perf_counter() - t0:.0f} s")
    kinds = ("asf", "amc", "bvh")
    print(f"  {'':7s} {'all':>6s}" + "".join(f" {k:>6s}" for k in kinds))
    for k in ("ok", "error", "crash", "hang", "memory"):
        print(f"  {k:7s} {counts[k]:6d}" + "".join(f" {per_kind[f, k]:6d}" for f in kinds))
    print(f"slowest case: {slowest[0]:.2f} s (case {slowest[1][0]}, {slowest[1][1]}, {slowest[1][2]:,} bytes)"
          if slowest[1] else "")
    for k, rows in examples.items():
        print(f"first {k} cases:")
        for index, done, detail in rows:
            print(f"  case {index} {done}: {detail.strip()[-300:]}")


if __name__ == "__main__":
    main()
