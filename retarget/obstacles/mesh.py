"""Triangle-mesh obstacles with exact, fast signed distance (numpy + a KD-tree).

How a query works (all points at once, no Python loop over points):

1. An upper bound ``u`` on each point's distance: the nearer of its nearest vertex
   and the exact distance to the triangle whose centroid is nearest.
2. Candidates: triangles whose bounding ball (centroid ``c_i``, radius ``r_i``) can
   hold a point closer than ``u``: ``|p - c_i| - r_i <= u``. A KD-tree over the
   centroids gives them (k nearest within ``u + max r``; points with more candidates
   than k are re-queried with a larger k, up to every face), so no closer triangle
   is ever skipped: the result is exact, not a grid approximation.
3. Exact point-triangle distance (Ericson's Voronoi-region method) for every
   candidate pair, vectorized; the nearest wins and is recomputed directly.
4. Sign from the angle-weighted pseudo-normal of the nearest feature (face, edge or
   vertex; Baerentzen & Aanaes 2005): for a closed, consistently wound mesh this is
   exactly the inside test. For an open (non-watertight) mesh it tells which side of
   the nearest surface piece the point is on, front (the winding's normal) = outside;
   near an open border that is a guess, so such meshes are flagged ``watertight = False``.

Engines (``Mesh(..., engine=...)``): ``"auto"`` (default) uses libigl's AABB tree
(``pip install "libigl>=2.6,<3"``, optional, multi-threaded C++) for steps 1-3 when it
is installed and the numpy search above otherwise; both are exact and agree with
``trimesh.proximity.signed_distance`` to rounding (bench/obstacles.py prints the figures).
``"trimesh"`` uses trimesh's own closest-point query (slow; the test reference).

``Obstacle.query(points, cutoff)`` adds the bounds pruning for the IK loop: points
farther than ``cutoff`` from the mesh's bounds get the box distance (a lower bound)
and ``exact = False`` without touching a triangle.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..errors import ParseError
from ..ranges import MAX_VALUE
from .base import DEFAULT_THRESHOLD_M, Obstacle

ENGINES = ("auto", "igl", "numpy", "trimesh")
#: Limits per mesh (docs/contacts-obstacles.md "Limits of a mesh"): beyond them a mesh is refused
#: with a one-line error before any search index is built (an index over 5 M triangles
#: took over 10 minutes and 4 GB)
MAX_FACES = 2_000_000
#: bytes of a mesh file, and of the members of a zip archive unpacked
MAX_FILE_BYTES = 1 << 30
#: [m] |x| of a vertex, in the file and once placed in the world (retarget.ranges)
MAX_COORD_M = MAX_VALUE
#: characters of a loader's own message quoted in an error
QUOTE_CHARS = 80
FIRST_K = 16  # candidates fetched per point before widening the search
_REGION_FACE, _A, _B, _C, _AB, _AC, _BC = range(7)


class _Index(NamedTuple):
    a: np.ndarray  # (F, 3) first corner
    ab: np.ndarray  # (F, 3) b - a
    ac: np.ndarray  # (F, 3) c - a
    d00: np.ndarray  # (F,) ab.ab
    d01: np.ndarray  # (F,) ab.ac
    d11: np.ndarray  # (F,) ac.ac
    radius: np.ndarray  # (F + 1,) bounding-ball radius per face (+ a 0 pad for "missing")
    pseudo: np.ndarray  # (F, 7, 3) pseudo-normal per region (face, A, B, C, AB, AC, BC)
    centroids: object  # cKDTree over face centroids
    verts: object  # cKDTree over the vertices in use
    eps: float  # [m] slack on bound comparisons (relative to the mesh size)


def _unit_rows(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def _build_index(V: np.ndarray, F: np.ndarray) -> _Index:
    from scipy.spatial import cKDTree

    tri = V[F]  # (F, 3, 3)
    a, ab, ac = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    fn = _unit_rows(np.cross(ab, ac))
    # Angle-weighted vertex normals.
    corners = np.empty((len(F), 3))
    for k in range(3):
        e1 = tri[:, (k + 1) % 3] - tri[:, k]
        e2 = tri[:, (k + 2) % 3] - tri[:, k]
        cos = np.einsum("ij,ij->i", _unit_rows(e1), _unit_rows(e2))
        corners[:, k] = np.arccos(np.clip(cos, -1.0, 1.0))
    vn = np.zeros((len(V), 3))
    for k in range(3):
        np.add.at(vn, F[:, k], corners[:, k, None] * fn)
    vn = _unit_rows(vn)
    # Edge normals: sum of the normals of the faces sharing the edge.
    edges = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])  # AB, BC, CA blocks
    key = np.sort(edges, axis=1)
    _, inverse = np.unique(key, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    en = np.zeros((inverse.max() + 1, 3))
    np.add.at(en, inverse, np.tile(fn, (3, 1)))
    en = _unit_rows(en)[inverse].reshape(3, len(F), 3)  # (edge kind, F, 3)
    pseudo = np.stack([fn, vn[F[:, 0]], vn[F[:, 1]], vn[F[:, 2]], en[0], en[2], en[1]], axis=1)
    centroid = tri.mean(axis=1)
    radius = np.linalg.norm(tri - centroid[:, None], axis=2).max(axis=1)
    used = np.unique(F)
    size = float(np.ptp(V, axis=0).max()) or 1.0
    return _Index(
        a, ab, ac,
        np.einsum("ij,ij->i", ab, ab), np.einsum("ij,ij->i", ab, ac), np.einsum("ij,ij->i", ac, ac),
        np.append(radius, 0.0), pseudo, cKDTree(centroid), cKDTree(V[used]), 1e-9 * size,
    )


def _closest_params(ix: _Index, P: np.ndarray, f: np.ndarray):
    """Closest point of triangle ``f[i]`` to point ``P[i]`` as ``a + s ab + t ac``.

    P : (M, 3), f : (M,) int -> s, t (M,), region (M,) int, squared distance (M,)
    (expanded form: cheap, exact to rounding; winners are recomputed directly)
    """
    ap = P - ix.a[f]
    ab, ac = ix.ab[f], ix.ac[f]
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    app = np.einsum("ij,ij->i", ap, ap)
    d00, d01, d11 = ix.d00[f], ix.d01[f], ix.d11[f]
    d3, d4, d5, d6 = d1 - d00, d2 - d01, d1 - d01, d2 - d11
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    conds = [
        (d1 <= 0) & (d2 <= 0),
        (d3 >= 0) & (d4 <= d3),
        (vc <= 0) & (d1 >= 0) & (d3 <= 0),
        (d6 >= 0) & (d5 <= d6),
        (vb <= 0) & (d2 >= 0) & (d6 <= 0),
        (va <= 0) & (d4 >= d3) & (d5 >= d6),
    ]
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        w_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        s = np.select(conds, [0.0, 1.0, d1 / (d1 - d3), 0.0, 0.0, 1.0 - w_bc], vb / denom)
        t = np.select(conds, [0.0, 0.0, 0.0, 1.0, d2 / (d2 - d6), w_bc], vc / denom)
    region = np.select(conds, [_A, _B, _AB, _C, _AC, _BC], _REGION_FACE)
    sq = app - 2.0 * (s * d1 + t * d2) + s * s * d00 + 2.0 * s * t * d01 + t * t * d11
    return s, t, region, np.maximum(sq, 0.0)


def _nearest_faces(ix: _Index, P: np.ndarray) -> np.ndarray:
    """(N,) index of the nearest triangle to each point (exact search)."""
    n_faces = len(ix.a)
    dv, _ = ix.verts.query(P, k=1)
    dc, ic = ix.centroids.query(P, k=1)
    ic = np.asarray(ic).reshape(-1)
    *_, sq1 = _closest_params(ix, P, ic)
    u = np.minimum(np.asarray(dv).reshape(-1), np.sqrt(sq1)) + ix.eps
    best = ic.copy()
    todo = np.arange(len(P))
    k = min(FIRST_K, n_faces)
    rmax = float(ix.radius.max())
    while len(todo):
        Pt, ut = P[todo], u[todo]
        dk, fk = ix.centroids.query(Pt, k=k, distance_upper_bound=float(ut.max()) + rmax + ix.eps)
        dk, fk = dk.reshape(len(todo), k), fk.reshape(len(todo), k)
        # Row bound per point (the tree bound above is one scalar for the batch).
        cand = dk <= ut[:, None] + ix.radius[fk]
        full = cand[:, -1] & (k < n_faces)  # the k-th is still a candidate: maybe more
        rows, cols = np.nonzero(cand & ~full[:, None])
        if len(rows):
            *_, sq = _closest_params(ix, Pt[rows], fk[rows, cols])
            grid = np.full((len(todo), k), np.inf)
            grid[rows, cols] = sq
            j = np.argmin(grid, axis=1)
            done = ~full
            pick = fk[np.arange(len(todo)), j]
            best[todo[done]] = pick[done]
        todo = todo[full]
        k = min(4 * k, n_faces)
    return best


@dataclass(frozen=True, eq=False)
class Mesh(Obstacle):
    """A triangle mesh obstacle (a solid when watertight).

    vertices : (V, 3) float [m] world positions; faces : (F, 3) int, counter-clockwise
    seen from outside. Zero-area faces are dropped (they hold no closest point that
    their neighbours do not). ``watertight`` tells whether the sign is an exact inside
    test (see the module notes).
    """

    vertices: np.ndarray
    faces: np.ndarray
    name: str = "mesh"
    threshold: float = DEFAULT_THRESHOLD_M
    repulsion: str = "bone"
    source: str = ""
    engine: str = "auto"

    def __post_init__(self):
        if self.engine not in ENGINES:
            raise ValueError(f"unknown mesh engine {self.engine!r}; choices: {', '.join(ENGINES)}")
        V = np.array(self.vertices, dtype=np.float64)
        F = np.array(self.faces, dtype=np.int64)
        if V.ndim != 2 or V.shape[1] != 3 or not np.all(np.isfinite(V)):
            raise ValueError(f"mesh {self.name!r}: vertices must be (V, 3) finite floats, got {V.shape}")
        if F.ndim != 2 or F.shape[1] != 3 or (F.size and (F.min() < 0 or F.max() >= len(V))):
            raise ValueError(f"mesh {self.name!r}: faces must be (F, 3) indices into the {len(V)} vertices")
        if len(F) > MAX_FACES:
            raise ValueError(f"mesh {self.name!r}: {len(F):,} triangles, at most {MAX_FACES:,} per mesh")
        if len(V) and np.abs(V).max() > MAX_COORD_M:
            raise ValueError(f"mesh {self.name!r}: a vertex lies {float(np.abs(V).max())!r} m from the origin on "
                             f"an axis: at most {MAX_COORD_M:,.0f} m")
        tri = V[F]
        area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        size = float(np.ptp(V, axis=0).max()) if len(V) else 0.0
        F = F[area2 > 1e-12 * size * size]
        if not len(F):
            raise ValueError(f"mesh {self.name!r} has no faces with area")
        for arr in (V, F):
            arr.flags.writeable = False
        object.__setattr__(self, "vertices", V)
        object.__setattr__(self, "faces", F)
        self._check_common()

    def __reduce__(self):
        # The search index is rebuilt where it is used (cheap), not shipped to workers.
        return (Mesh, (self.vertices, self.faces, self.name, self.threshold, self.repulsion, self.source, self.engine))

    @property
    def _index(self) -> _Index:
        ix = self.__dict__.get("_cached_index")
        if ix is None:
            ix = _build_index(self.vertices, self.faces)
            object.__setattr__(self, "_cached_index", ix)
        return ix

    @property
    def watertight(self) -> bool:
        """Every edge shared by exactly two faces, wound oppositely."""
        F = self.faces
        directed = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
        und = np.sort(directed, axis=1)
        _, counts = np.unique(und, axis=0, return_counts=True)
        _, dcounts = np.unique(directed, axis=0, return_counts=True)
        return bool(np.all(counts == 2) and np.all(dcounts == 1))

    @property
    def engine_used(self) -> str:
        """The engine queries run on: "igl", "numpy" or "trimesh"."""
        if self.engine == "auto":
            return "igl" if _igl_tree(self) is not None else "numpy"
        return self.engine

    def closest(self, points):
        """Nearest surface point of each point (N, 3) [m] -> (closest (N, 3), face (N,) int, region (N,) int)."""
        from .base import as_points

        P = np.ascontiguousarray(as_points(points))
        ix = self._index
        engine = self.engine_used
        if engine == "igl":
            tree = _igl_tree(self)
            if tree is None:
                raise ImportError('mesh engine "igl" needs libigl: pip install "libigl>=2.6,<3"')
            _, f, _ = tree.squared_distance(self.vertices, self.faces, P)
            f = np.asarray(f, dtype=np.int64)
        elif engine == "trimesh":
            import trimesh

            _, _, f = trimesh.proximity.closest_point(self.to_trimesh(), P)
            f = np.asarray(f, dtype=np.int64)
        else:
            f = _nearest_faces(ix, P)
        s, t, region, _ = _closest_params(ix, P, f)
        q = ix.a[f] + s[:, None] * ix.ab[f] + t[:, None] * ix.ac[f]
        return q, f, region

    def _distance(self, points):
        ix = self._index
        q, f, region = self.closest(points)
        diff = points - q
        r = np.linalg.norm(diff, axis=1)
        pn = ix.pseudo[f, region]
        sgn = np.where(np.einsum("ij,ij->i", diff, pn) < 0, -1.0, 1.0)
        tiny = r <= ix.eps * 1e-3
        normal = np.where(tiny[:, None], pn, sgn[:, None] * np.divide(diff, r[:, None], out=np.zeros_like(diff), where=~tiny[:, None]))
        return sgn * r, normal

    def bounds(self):
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    def to_trimesh(self):
        import trimesh

        return trimesh.Trimesh(self.vertices.copy(), self.faces.copy(), process=False)


def _igl_tree(mesh: Mesh):
    """libigl's AABB tree over the mesh, built once per obstacle; None without libigl."""
    if "_igl" in mesh.__dict__:
        return mesh.__dict__["_igl"]
    tree = None
    if mesh.engine in ("auto", "igl"):
        try:
            import igl

            tree = igl.AABB()
            tree.init(mesh.vertices, mesh.faces)
        except (ImportError, AttributeError, TypeError):
            tree = None  # libigl absent or an API this code does not know: numpy engine
    object.__setattr__(mesh, "_igl", tree)
    return tree


def load_mesh(path, *, translate=(0.0, 0.0, 0.0), rotation=None, scale=1.0, name: str | None = None,
              threshold: float = DEFAULT_THRESHOLD_M, repulsion: str = "bone", engine: str = "auto") -> Mesh:
    """A mesh file (anything trimesh loads: OBJ, STL, PLY, GLB, ...) placed in the world.

    The file is in metres; each vertex becomes ``rotation @ (scale * v) + translate``
    (scale first, then rotation (3, 3), then translation [m]). ``scale`` is a float or
    (3,) of positive factors. Scenes (GLB) are flattened into one mesh.

    This is the one place a mesh file is read: every failure (a missing or unreadable
    file, a format trimesh does not know, whatever its readers raise on a corrupt file,
    a mesh beyond :data:`MAX_FACES`, :data:`MAX_FILE_BYTES` or :data:`MAX_COORD_M`) is a
    one-line :class:`~retarget.errors.ParseError` naming the file (the config layer
    turns it into a ConfigError naming the key).
    """
    path = Path(path)
    try:
        _precheck(path)
    except OSError as err:
        raise ParseError(path, None, f"cannot read: {err.strerror or err}") from None
    import trimesh

    try:
        loaded = trimesh.load(str(path), force="mesh")
    except OSError as err:  # the file could not be read (permissions, I/O), whatever its content
        raise ParseError(path, None, f"cannot read: {err.strerror or _reason(err)}") from None
    except Exception as err:  # noqa: BLE001 -- trimesh's readers raise any type on a bad file; the file is the cause
        reason = _reason(err).replace(str(path), path.name)  # some readers name the file: no absolute path
        raise ParseError(path, None, f"not a mesh trimesh can read ({reason})") from err
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ParseError(path, None, "holds no triangle mesh")
    if len(loaded.faces) > MAX_FACES:  # before the vertex transform, the Mesh and its index
        raise ParseError(path, None, f"{len(loaded.faces):,} triangles: at most {MAX_FACES:,} per mesh")
    s = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,))
    if not np.all(np.isfinite(s) & (s > 0)):
        raise ValueError(f"scale must be > 0, got {scale!r}")
    R = np.eye(3) if rotation is None else np.asarray(rotation, dtype=np.float64)
    V = np.asarray(loaded.vertices, dtype=np.float64)
    if not np.isfinite(V).all() or (V.size and np.abs(V).max() > MAX_COORD_M):
        raise ParseError(path, None, f"vertex coordinates must be finite and at most {MAX_COORD_M:,.0f} in magnitude")
    V = (V * s) @ R.T + np.asarray(translate, dtype=np.float64)
    try:
        return Mesh(V, np.asarray(loaded.faces), name=name or path.stem, threshold=threshold,
                    repulsion=repulsion, source=str(path), engine=engine)
    except ValueError as err:
        raise ParseError(path, None, str(err)) from None


def _precheck(path: Path) -> None:
    """What can be told before trimesh reads the file: it exists, its format is known,
    its size (and a zip's unpacked members') is within MAX_FILE_BYTES, and a binary
    STL's header does not declare more than MAX_FACES triangles. Raises ParseError."""
    if not path.is_file():
        raise ParseError(path, None, "no such file" if not path.exists() else "not a file")
    import trimesh

    formats = sorted(trimesh.available_formats())
    kind = next((f for f in sorted(formats, key=len, reverse=True) if path.name.lower().endswith("." + f)), None)
    if kind is None:
        what = f"unknown mesh format {_cut(path.suffix)!r}" if path.suffix else "no file extension"
        raise ParseError(path, None, f"{what}: the format is told by the extension; formats: {', '.join(formats)}")
    size = path.stat().st_size
    if size > MAX_FILE_BYTES:
        raise ParseError(path, None, f"{size:,} bytes: a mesh file may hold at most {MAX_FILE_BYTES:,}")
    if kind == "stl":
        with open(path, "rb") as f:
            _stl_header(f.read(84), path, size)
    elif kind == "zip":
        import zipfile

        try:
            with zipfile.ZipFile(path) as zf:
                members = [m for m in zf.infolist() if not m.is_dir()]
                unpacked = sum(m.file_size for m in members)
                if unpacked > MAX_FILE_BYTES:
                    raise ParseError(path, None, f"unpacks to {unpacked:,} bytes: at most {MAX_FILE_BYTES:,}")
                for m in members:
                    if m.filename.lower().endswith(".stl"):
                        with zf.open(m) as f:
                            _stl_header(f.read(84), path, m.file_size, f" ({_cut(m.filename)})")
        except zipfile.BadZipFile as err:
            raise ParseError(path, None, f"not a zip archive ({_reason(err)})") from None


def _stl_header(head: bytes, path: Path, size: int, member: str = "") -> None:
    """Refuse a binary STL whose header declares more than MAX_FACES triangles (ASCII
    STL, which starts with ``solid`` and is not the binary size, is left to the reader)."""
    if len(head) < 84:
        return
    n = int.from_bytes(head[80:84], "little")
    binary = size == 84 + 50 * n or not head.lstrip().lower().startswith(b"solid")
    if binary and n > MAX_FACES:
        raise ParseError(path, None, f"binary STL{member} declares {n:,} triangles: at most {MAX_FACES:,} per mesh")


def _cut(text: str) -> str:
    return text if len(text) <= QUOTE_CHARS else text[:QUOTE_CHARS] + "..."


def _reason(err: BaseException) -> str:
    """A loader's exception as a short line: its type and the start of its message."""
    text = " ".join(str(err).split())
    return f"{type(err).__name__}: {_cut(text)}" if text else type(err).__name__


def from_trimesh(mesh, **kw) -> Mesh:
    """A Mesh obstacle from a trimesh.Trimesh already in world metres."""
    return Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), **kw)


