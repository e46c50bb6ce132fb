"""What every module shares: sentinels, lane idioms, the render result, files (DESIGN §10).

The lowest layer of the package: it imports nothing of the project but the
backend, so the substrate (``scene``, ``grid``, ``trace``, ``shading``, …) and
both renderers can use it. What the two *drivers* share above the substrate
(settings validation, ``prepare``) is in :mod:`.pipeline`.

- Sentinels: :data:`NONE` ("no object", "no face", "no row"), :data:`INF`; the options of
  ``dr.freeze`` (:data:`FREEZE`), and frozen calls that replay (:func:`freeze`); the mode of
  a wide scatter-reduction (:func:`reduce_mode`).
- Device arrays from numpy in Dr.Jit's own memory (:func:`device`).
- Python's ``round`` of a numpy array, bit for bit (:func:`exact_round`).
- Lane idioms: :func:`expand` (``n`` items × ``m`` lanes each), :func:`n_true`
  and :func:`total` (a Python int from a mask or an array), :func:`concat`,
  :func:`plane_t` (the ray–plane distance, the one expression every
  known-object ray uses, bit-identical to the clipping in :func:`.trace.clip`).
- Sums that do not depend on the order of their terms (:class:`ExactSum`): every float
  scatter-add of the renderers, so that a rerun gives the same bytes.
- The result of a render (:class:`Render`), numpy conversion of images and id
  AOVs, the progress bar.
- Atomic file writes (write to a temporary file, then rename).
"""

from __future__ import annotations

import dataclasses
import functools
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import drjit as dr
import numpy as np

from .backend import Array3f, Float, Float64, Int64, UInt32

#: "No object" / "no face" / "no row".
NONE = 0xFFFFFFFF
INF = float("inf")

#: The options of every ``dr.freeze`` of the project (DESIGN §9). Inputs are always opaque: a
#: literal that later arrives as an array recorded anew (the eye of the first vision beam of every
#: render). A frozen function records once per scene (the grid's bounds, the lights and the Mitsuba
#: scene are part of its key) and per input layout, so a process that renders many scenes (the test
#: suite, ``beamtracer reproduce``) records many times by design: Dr.Jit's warning after 10 would
#: fire there without a fault. What matters, that a second render of a scene records nothing, is
#: tested (tests/test_accel.py).
FREEZE = {"auto_opaque": False, "warn_after": 10_000}


def map_arrays(tree, f):
    """``tree`` with every flat Dr.Jit array ``x`` in it replaced by ``f(x)``, in traversal order
    (arrays nested in tuples, lists, dicts, Dr.Jit static arrays such as ``Array3f`` and
    dataclasses; anything else as it is)."""
    if isinstance(tree, (tuple, list)):
        return type(tree)(map_arrays(y, f) for y in tree)
    if isinstance(tree, dict):
        return {k: map_arrays(v, f) for k, v in tree.items()}
    if dataclasses.is_dataclass(tree) and not isinstance(tree, type):
        new = {fl.name: map_arrays(getattr(tree, fl.name), f) for fl in dataclasses.fields(tree) if fl.init}
        if all(v is getattr(tree, k) for k, v in new.items()):
            return tree     # the same object, with what is set on it beside its fields
        return dataclasses.replace(tree, **new)
    if not dr.is_array_v(tree):
        return tree
    if dr.depth_v(tree) > 1:
        return type(tree)(*(map_arrays(tree[i], f) for i in range(len(tree))))
    return f(tree)


def _copy(x):
    """``x`` in memory of its own (a scatter: a gather by ``arange`` is elided as an identity)."""
    y = dr.empty(type(x), dr.width(x))
    dr.scatter(y, x, dr.arange(UInt32, dr.width(x)))
    return y


def distinct(tree, others=()):
    """``tree`` (nested as for :func:`map_arrays`) with no variable in it twice, nor one that
    ``others`` holds: a repeated one is replaced by a copy in memory of its own. The values are
    the same.

    ``dr.freeze`` keys a recording on how many distinct variables its inputs hold (drjit 1.5), and
    equal literals are one variable: the eye ``(0, y, 0)`` broadcast gives its x and z one index. A
    vision beam (apex the eye) and a shadow beam (apex a light) of the same frozen beam test then
    had two layouts, and the first render of a process recorded the test twice (DESIGN §9)."""
    seen: set[int] = set()
    map_arrays(others, lambda x: seen.add(x.index) or x)

    def one(x):
        if x.index in seen:
            x = _copy(x)
        seen.add(x.index)
        return x

    return map_arrays(tree, one)


def widths(tree) -> set[int]:
    """The widths of the arrays in ``tree`` (nested as for :func:`map_arrays`)."""
    out: set[int] = set()

    def one(x):
        out.add(dr.width(x))
        return x

    map_arrays(tree, one)
    return out


def free_width(w: int, taken: set[int]) -> int:
    """The least width ``≥ w`` not in ``taken``.

    ``dr.freeze`` also keys a recording on which of its inputs share a width (drjit 1.5: "size
    equivalence classes") and on width 1 (a scalar to it): a wavefront whose width happens to
    equal that of one of the grid's tables recorded anew (measured: ``room`` 256², bt 8×8, the
    beam test twice and a ray-tree depth five times in a first render). Frozen callers pad their
    wavefront to this width (:func:`pad`) with ``taken`` the widths of their other inputs."""
    while w in taken:
        w += 1
    return w


def pad(tree, w: int, w2: int):
    """The arrays of width ``w`` in ``tree`` padded to ``w2`` with copies of their first lane."""
    if w2 == w:
        return tree
    lane = dr.arange(UInt32, w2)
    src = dr.select(lane < dr.opaque(UInt32, w), lane, 0)   # w opaque: one kernel for every width
    return map_arrays(tree, lambda x: dr.gather(type(x), x, src) if dr.width(x) == w else x)


def unpad(tree, w2: int, w: int):
    """The arrays of width ``w2`` in ``tree`` cut to their first ``w`` lanes (undoes :func:`pad`)."""
    if w2 == w:
        return tree
    lane = dr.arange(UInt32, w)
    return map_arrays(tree, lambda x: dr.gather(type(x), x, lane) if dr.width(x) == w2 else x)


def frozen(fn):
    """``dr.freeze(fn)`` with :data:`FREEZE`, its every call a scope of its own.

    Dr.Jit orders a kernel's statements by scope before their order in the graph, and a frozen
    function's first call (the recording) runs its symbolic loops, which open scopes, where a
    replay opens none. So what was computed after a recording sat in a later scope than what
    was computed before it, and after a replay in the same one: the kernels after a beam test
    had one text at a render's first level and another at every later level, each compiled
    (``cubes`` 1024², bt 8×8, on an empty cache: 7 kernels of 5 families; DESIGN §9). A new
    scope before and after every call makes the two cases one. ``.recording`` is the frozen
    function (``n_recordings``, ``clear``)."""
    rec = dr.freeze(fn, **FREEZE)
    backend = dr.backend_v(Float)

    def call(*args, **kwargs):
        dr.detail.new_scope(backend)
        out = rec(*args, **kwargs)
        dr.detail.new_scope(backend)
        return out

    functools.update_wrapper(call, fn)
    call.recording = rec
    return call


def freeze(fn=None, *, wavefront: tuple[int, ...] = ()):
    """``fn`` frozen (``dr.freeze`` with :data:`FREEZE`), called so that one recording serves
    every call of the same scene and settings (DESIGN §9).

    The positional arguments at ``wavefront`` (one lane a ray or a beam: what changes from call
    to call) hold no variable twice, nor one of the other arguments (:func:`distinct`; those are
    the same objects at every call, the grid passed twice included), and are padded past a width
    that would make ``dr.freeze`` record again (:func:`free_width`, against the widths of the
    other arguments), the results cut back (:func:`unpad`). ``fn`` must not write to its inputs:
    a padding lane repeats the first lane. ``.recording`` is the frozen function
    (``n_recordings``, ``clear``)."""
    if fn is None:
        return functools.partial(freeze, wavefront=wavefront)
    scoped = frozen(fn)
    rec = scoped.recording

    def call(*args, **kwargs):
        if not wavefront:
            return scoped(*args, **kwargs)
        rest = ([a for i, a in enumerate(args) if i not in wavefront], kwargs)
        lanes = distinct([args[i] for i in wavefront], others=rest)
        w = max(widths(lanes[0]))       # the lanes' width (a field may be a width-1 scalar)
        w2 = free_width(w, widths(rest) | {1})
        padded = dict(zip(wavefront, pad(lanes, w, w2)))
        args = tuple(padded.get(i, a) for i, a in enumerate(args))
        return unpad(scoped(*args, **kwargs), w2, w)

    functools.update_wrapper(call, fn)
    call.recording = rec
    return call


def reduce_mode(terms, target) -> dr.ReduceMode:
    """The ``mode`` of a scatter-reduction of ``terms`` (an index array or its width) into
    ``target`` (an array or its size) that is as large as an image or a lattice: Dr.Jit's
    ``Auto`` where the terms are at least as many as the target's entries, else atomics
    pre-reduced within a SIMD packet (``Local``).

    ``Auto`` on the LLVM backend *expands* a target of up to :func:`drjit.expand_threshold`
    entries (2^20: the film of a 1024² image) into one copy per thread on every call, then
    adds the copies up: a memset, a copy and a reduction of the whole target, which pays for
    itself over many terms (a 2 M-leaf wavefront into the film) and not over few (a level's
    corner claims in the lattice, DESIGN §9). The same bytes in any mode: integer sums, min
    and max do not depend on order. Small targets where many terms meet (the seen ids,
    per-region flags) keep ``Auto`` (no call here)."""
    n = target if isinstance(target, int) else dr.width(target)
    k = terms if isinstance(terms, int) else dr.width(terms)
    return dr.ReduceMode.Auto if k >= n else dr.ReduceMode.Local


# ---------------------------------------------------------------- lanes
@dataclass(frozen=True)
class Lanes:
    """``n`` items expanded to ``m`` lanes each (:func:`expand`): lane ``k`` is item ``r``, copy ``q``."""

    r: UInt32   # the item of each lane
    q: UInt32   # the lane's index within its item, 0 … m − 1


def expand(n: int, m: int) -> Lanes:
    """Lanes ``k = r m + q`` for ``r < n``, ``q < m`` (gather per-item data with ``r``); ``m``
    reaches the kernel as an opaque value (one kernel whatever the subdivision or level)."""
    k = dr.arange(UInt32, n * m)
    mo = dr.opaque(UInt32, m)
    r = k // mo
    return Lanes(r, k - r * mo)


def u32(v: int) -> UInt32:
    """``v`` as an opaque ``UInt32``: a size, a level's side, a subdivision that reaches a kernel
    as a value, not as a literal baked into its text (one kernel for every configuration;
    DESIGN §9, "Opaque values")."""
    return dr.opaque(UInt32, int(v))


def f32(v: float) -> Float:
    """``v`` as an opaque ``Float`` (float32, as a literal would round it; :func:`u32`)."""
    return dr.opaque(Float, float(v))


def as_opaque(t, v):
    """``v`` as an opaque value of type ``t``, unless it already is a Dr.Jit array (a tolerance
    reaches a frozen function as an input, not as a literal and a part of its key)."""
    return v if isinstance(v, t) else dr.opaque(t, v)


def opaque3(v) -> Array3f:
    """A 3-vector of Python floats as an opaque ``Array3f`` (:func:`f32` per component): a light's
    position, a scene's ambient term (DESIGN §9, "Opaque values")."""
    x, y, z = map(float, v)
    return Array3f(f32(x), f32(y), f32(z))


def shift_of(n: int) -> UInt32:
    """``log2 n`` of a power of two as an opaque shift: ``x // n == x >> shift_of(n)``."""
    assert n > 0 and n & (n - 1) == 0, n
    return u32(n.bit_length() - 1)


def full_opaque(t, value, n: int):
    """``n`` lanes of ``value`` as an opaque value of type ``t``: ``dr.full`` bakes its value into
    the kernel as a literal, and a value that changes with the resolution or the level (a ray's
    spread) compiled the kernel anew (DESIGN §9, "Opaque values")."""
    return dr.zeros(t, n) + dr.opaque(t, value)


#: The alignment (bytes) of a numpy buffer that Dr.Jit maps: a packet of 8 lanes of 64 bits.
ALIGN = 64


def aligned(a) -> np.ndarray:
    """The numpy array ``a``, C-contiguous and starting at a multiple of :data:`ALIGN` bytes (a copy
    where it is not).

    Dr.Jit maps a numpy buffer as it is and declares its loads ``align 1`` where the buffer is not
    aligned to a packet, ``align 32`` (a scalar: ``align 4``) where it is: numpy aligns to 16 bytes,
    so the same kernel came in two texts, by chance, and one was compiled again (DESIGN §9)."""
    a = np.ascontiguousarray(a)
    if a.ctypes.data % ALIGN == 0:
        return a
    buf = np.empty(a.nbytes + ALIGN, np.uint8)
    off = -buf.ctypes.data % ALIGN
    out = buf[off:off + a.nbytes].view(a.dtype).reshape(a.shape)
    out[...] = a
    return out


def device(t, a):
    """The numpy array ``a`` as a Dr.Jit array of type ``t``, copied into Dr.Jit's own memory.

    ``t(a)`` alone maps numpy's buffer, whose alignment varies from one
    allocation to the next, and ``dr.freeze`` keys a recording on that
    alignment (DESIGN §9): a grid built again for the same scene re-recorded
    every frozen beam test (measured). A scatter copies it into Dr.Jit's own,
    aligned memory (a gather by ``arange`` would be elided as an identity),
    from a buffer :func:`aligned` (the copy's kernel has one text).
    """
    y = _copy(t(aligned(a)))
    dr.eval(y)
    return y


def two_lanes(idx: UInt32) -> UInt32:
    """The index array ``idx`` evaluated, its lane repeated if it has one: a kernel of one lane is a
    kernel of its own (Dr.Jit loads every input as a scalar), compiled for the scene whose data
    happens to give one lane; two lanes share the kernel of any width, the index an input of it
    either way (DESIGN §9, "Opaque values")."""
    if dr.width(idx) == 1:
        idx = dr.gather(UInt32, idx, dr.zeros(UInt32, 2))
    dr.eval(idx)
    return idx


def n_true(mask) -> int:
    """Number of true lanes (a Python int; synchronises)."""
    return int(np.array(dr.count(mask)).ravel()[0]) if dr.width(mask) else 0


def total(x) -> int:
    """Sum of an integer array (a Python int; synchronises)."""
    return int(np.array(dr.sum(x)).ravel()[0]) if dr.width(x) else 0


def exact_round(a, digits: int) -> np.ndarray:
    """Python's ``round(x, digits)`` of every entry of ``a`` (float64), bit for bit, and ``-0.0``
    as ``0.0``: the scene files' rounding (:mod:`.scene`, ``digits`` 9: 1e-9 m, enough for
    sub-pixel objects, and it hides last-bit differences of libm between machines, so that
    generated scene files are byte-identical), vectorised.

    ``rint(x · 10^d) / 10^d`` is that value wherever the scaled ``x`` is not within 10^-3 of a
    half (its product rounds by at most ``|x 10^d| 2^-53 < 2^-10`` below ``2^43``, and the
    quotient is the double nearest the decimal, as ``round``'s); the other entries (near a tie,
    huge, or not finite) take ``round`` itself. Writing ``crowd``'s 480,000 coordinates took
    1.1 s with ``round`` alone, in every process that hashes the scene (DESIGN §3)."""
    a = np.asarray(a, dtype=np.float64)
    src = a.reshape(-1)
    scale = 10.0 ** digits
    with np.errstate(over="ignore", invalid="ignore"):
        p = src * scale
        out = np.rint(p) / scale
        doubt = ~((np.abs(p) < 2.0 ** 43) & (np.abs(np.abs(p - np.trunc(p)) - 0.5) > 1e-3))
    idx = np.flatnonzero(doubt)
    if len(idx):
        out[idx] = [round(float(x), digits) for x in src[idx]]
    out[out == 0] = 0.0
    return out.reshape(a.shape)


def ceil_to(x: int, m: int) -> int:
    """``x`` rounded up to a multiple of ``m``."""
    return (x + m - 1) // m * m


def concat(vals: list):
    """Concatenate Dr.Jit arrays of one type (flat or 3-vectors) end to end."""
    t = type(vals[0])
    dr.eval(*vals)      # in one kernel: scattered one by one (or a vector's components apart), each
                        # lazy part was a kernel of its own
    if dr.size_v(t) == 3:
        return t(*[concat([v[k] for v in vals]) for k in range(3)])
    sizes = [dr.width(v) for v in vals]
    out = dr.empty(t, sum(sizes))
    off = 0
    for v, n in zip(vals, sizes):
        dr.scatter(out, v, dr.arange(UInt32, n) + dr.opaque(UInt32, off))
        off += n
    return out


def cat(vals: list):
    """:func:`concat`, or the one array itself."""
    return vals[0] if len(vals) == 1 else concat(vals)


def plane_t(n: Array3f, d, o: Array3f, v: Array3f):
    """Distance along ``v`` from ``o`` to the plane ``n · x = d``.

    The one expression of every known-object ray (a ray whose face is known:
    no traversal). It is the same floating-point expression as the clipping in
    :func:`.trace.clip`, so a known-object ray lands bit-identically where the
    traced ray would.
    """
    return (d - dr.dot(n, o)) / dr.dot(n, v)


# ------------------------------------------------------------------ sums
#: Fixed-point resolution of :class:`ExactSum`: terms are rounded to multiples of 2^-SUM_BITS.
SUM_BITS = 32


class ExactSum:
    """Per-index sums of floats (``Float`` or ``Array3f``) independent of the order of their terms.

    Dr.Jit's float ``scatter_reduce(Add)`` runs as atomics on every thread, and
    which thread adds first changes the rounding: two renders of one scene
    differed in the last bit of a few thousand pixels, and through a threshold
    in the count of penumbra samples (DESIGN §9). Here each term is rounded to
    a multiple of 2^-:data:`SUM_BITS` and added as a 64-bit integer. Integer
    addition is associative, so the sum is the same bytes whatever order the
    threads add in. Terms and sums must stay below 2^(63 − SUM_BITS) = 2^31 in
    magnitude (radiance, weights and solid-angle fractions are far below it);
    the rounding costs at most 2^-(SUM_BITS+1) a term, below a float's ulp at 1
    for sums of up to 2^8 such terms per index.
    """

    SCALE = float(2 ** SUM_BITS)

    def __init__(self, t, n: int, image: bool = False):
        """``n`` sums of type ``t``; ``image``: the sums are a film (as many as an image's pixels),
        whose scatter-reductions may expand the target (:func:`reduce_mode`). Other sums, of a
        wavefront's size, reduce within a SIMD packet (``Local``): an expanded reduction bakes
        its target's size into the kernel, and a size that changes from call to call (a
        wavefront's, the penumbra points') compiled a kernel anew each time (DESIGN §9)."""
        if t not in (Float, Array3f):
            raise TypeError(f"ExactSum of {t.__name__}: expected Float or Array3f")
        self.t = t
        self.image = image
        self.parts = [dr.zeros(Int64, n) for _ in range(3 if t is Array3f else 1)]

    def _terms(self, value) -> list:
        """Per part, the terms ``value`` as integers in units of 2^-SUM_BITS."""
        comps = [value[c] for c in range(3)] if self.t is Array3f else [value]
        return [Int64(dr.round(Float(v) * self.SCALE)) for v in comps]

    def add(self, value, index: UInt32, active=True) -> None:
        """``sum[index[k]] += value[k]`` where ``active[k]``."""
        terms = self._terms(value)
        mode = reduce_mode(index, self.parts[0]) if self.image else dr.ReduceMode.Local
        if mode != dr.ReduceMode.Local:
            # An expanded reduction bakes the film's size into its kernel: the terms (the
            # radiance) are computed by a kernel of their own, which every resolution shares.
            dr.eval(terms, index, active)
        for part, v in zip(self.parts, terms):
            dr.scatter_reduce(dr.ReduceOp.Add, part, v, index, active, mode=mode)

    def put(self, value, index: UInt32, active=True) -> None:
        """``sum[index[k]] = value[k]`` where ``active[k]``: the only term of indices that get no
        other (a plain scatter, no atomics; the same bytes as :meth:`add` on a zero sum)."""
        for part, v in zip(self.parts, self._terms(value)):
            dr.scatter(part, v, index, active)

    def eval(self) -> None:
        dr.eval(*self.parts)

    def value(self):
        """The sums, as ``Float`` or ``Array3f`` (rounded once from the exact integer sums)."""
        comps = [Float(Float64(p) * (1.0 / self.SCALE)) for p in self.parts]
        return Array3f(*comps) if self.t is Array3f else comps[0]


# --------------------------------------------------------------- results
@dataclass
class Render:
    """A finished render: image, AOV layers and statistics."""

    image: np.ndarray               # (H, W, 3) linear RGB
    layers: dict[str, np.ndarray]   # (H, W) AOVs
    stats: dict
    regions: list | None = None     # beam tracer with record_regions: its uniform regions
    seen: dict | None = None        # ids of objects hit by samples / blocking their shadow rays


def image_to_numpy(img: Array3f, W: int, H: int) -> np.ndarray:
    """An ``Array3f`` of ``W H`` pixels (row-major) as an ``(H, W, 3)`` float32 image."""
    return np.stack([np.array(img[k]) for k in range(3)], axis=-1).reshape(H, W, 3).astype(np.float32)


def ids_to_numpy(ids: UInt32, W: int, H: int, group: np.ndarray | None = None) -> np.ndarray:
    """Object ids of ``W H`` pixels as an ``(H, W)`` float32 AOV, :data:`NONE` as −1; ``group``:
    per object the id shown (a mesh's pieces share their mesh's, ``Scene.object_group``)."""
    a = np.array(ids).astype(np.int64)
    a[a == NONE] = -1
    if group is not None:
        a[a >= 0] = group[a[a >= 0]]
    return a.reshape(H, W).astype(np.float32)


def id_layers(scene, obj: UInt32, face: UInt32, blockers: dict, W: int, H: int) -> dict:
    """The id layers of a render (DESIGN §5.7) from per-pixel ids: ``object`` (a mesh's pieces as
    their mesh, ``Scene.object_group``), ``face`` (the global face index, ``scene.polyhedra``:
    the object's ``first_face`` plus its face) and per point light ``k`` its ``blocker_<k>`` (the
    polyhedron), each −1 where there is none; a blocker :data:`NONE` − 1 (a shadow whose blocker
    was not named, the beam tracer's ``UNNAMED``) is −2."""
    o, f = np.asarray(obj), np.asarray(face)               # one copy each (a render's last step: kept lean)
    seen = o != NONE
    hit = seen & (f != NONE)
    oi = np.where(seen, o, 0)
    group = np.asarray(scene.object_group)
    layers = {"object": np.where(seen, group[oi], -1).astype(np.float32).reshape(H, W),
              "face": np.where(hit, scene.polyhedra.first_face[oi] + f, -1).astype(np.float32).reshape(H, W)}
    for k, b in blockers.items():
        a = np.array(b).astype(np.int64)
        layers[f"blocker_{k}"] = np.where(a == NONE, -1, np.where(a == NONE - 1, -2, a)).reshape(H, W).astype(np.float32)
    return layers


# -------------------------------------------------------------- progress
class _NoBar:
    def update(self, n=1):
        pass

    def close(self):
        pass


def progress_bar(total_: int, enabled: bool, label: str, unit: str = "chunk"):
    """A tqdm bar over ``total_`` steps, or a silent stand-in (disabled, or a single step)."""
    if not enabled or total_ <= 1:
        return _NoBar()
    from tqdm import tqdm
    return tqdm(total=total_, desc=label, unit=unit, leave=False)


# ----------------------------------------------------------------- files
def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically (temporary file in the same folder, then rename)."""
    atomic_write_bytes(path, text.encode())


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically: nothing is half written if the process dies."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
