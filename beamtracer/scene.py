"""The scene model: one description that the beam tracer, the ray tracer and
Mitsuba all read (DESIGN §2–3).

A scene is a pinhole camera, materials (``diffuse`` with an optional
checkerboard or image texture, ``mirror``, ``dielectric``), lights (``point``
and ``sphere``), an ambient term, a background colour and a list of convex
polyhedra, each with a material and, when textured, one planar (u, v) frame per
face. On disk it is versioned JSON (``"format": "beamtracer-scene",
"version": 1``); :func:`load` validates everything and rejects bad input with a
:class:`~beamtracer.errors.SceneError` that names the file and the field.

.. note::
   Units are metres; colours are linear RGB. Point and sphere light
   intensities are radiant intensities ``I`` in W/sr per channel: a point light
   gives irradiance ``E = I cosθ / r²``; a sphere light of radius ``ρ`` has
   uniform radiance ``I / (π ρ²)``. A face's texture coordinates are
   ``u = (p − o) · U`` and ``v = (p − o) · V`` for its frame ``(o, U, V)``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .common import atomic_write_text
from .errors import SceneError
from .polyhedra import Polyhedron, PolyhedronError, penetration

FORMAT = "beamtracer-scene"
VERSION = 1


# ---------------------------------------------------------------- the model
@dataclass(frozen=True)
class Camera:
    """Pinhole camera; ``fov`` is the vertical field of view in degrees."""

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float]
    fov: float
    width: int
    height: int

    def with_resolution(self, width: int, height: int) -> "Camera":
        return Camera(self.eye, self.target, self.up, self.fov, int(width), int(height))


@dataclass(frozen=True)
class Texture:
    """``checkerboard`` (two colours, square period ``scale`` in uv units) or
    ``image`` (a file, sRGB-decoded to linear, repeated with period ``scale``)."""

    type: str
    color0: tuple[float, float, float] = (0.0, 0.0, 0.0)
    color1: tuple[float, float, float] = (1.0, 1.0, 1.0)
    scale: float = 1.0
    path: str | None = None
    image: np.ndarray | None = field(default=None, repr=False, compare=False)


@dataclass(frozen=True)
class Material:
    """``diffuse`` (albedo × optional texture), ``mirror`` or ``dielectric``."""

    name: str
    type: str
    albedo: tuple[float, float, float] = (0.0, 0.0, 0.0)
    reflectance: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ior: float = 1.5
    texture: Texture | None = None


@dataclass(frozen=True)
class Light:
    """``point`` (``position``) or ``sphere`` (``position`` is its centre, ``radius``)."""

    type: str
    position: tuple[float, float, float]
    intensity: tuple[float, float, float]
    radius: float = 0.0


@dataclass(frozen=True, eq=False)
class Object:
    """A convex polyhedron with a material (index into ``Scene.materials``)."""

    polyhedron: Polyhedron
    material: int
    uv: np.ndarray | None = field(default=None, repr=False)  # (F, 9) frames o, U, V


@dataclass(frozen=True, eq=False)
class Scene:
    name: str
    camera: Camera
    materials: tuple[Material, ...]
    lights: tuple[Light, ...]
    objects: tuple[Object, ...]
    ambient: tuple[float, float, float] = (0.0, 0.0, 0.0)
    background: tuple[float, float, float] = (0.0, 0.0, 0.0)
    max_depth: int = 5
    source: str = "<memory>"

    # ------------------------------------------------------------- queries
    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounding box of all polyhedra."""
        lo = np.min([o.polyhedron.bounds[0] for o in self.objects], axis=0)
        hi = np.max([o.polyhedron.bounds[1] for o in self.objects], axis=0)
        return lo, hi

    def material_of(self, obj: Object) -> Material:
        return self.materials[obj.material]

    def counts(self) -> dict[str, Any]:
        lo, hi = self.bounds
        return {
            "name": self.name,
            "polyhedra": len(self.objects),
            "faces": int(sum(len(o.polyhedron.faces) for o in self.objects)),
            "vertices": int(sum(len(o.polyhedron.vertices) for o in self.objects)),
            "lights": {t: sum(l.type == t for l in self.lights) for t in ("point", "sphere")},
            "materials": {m.name: sum(o.material == i for o in self.objects)
                          for i, m in enumerate(self.materials)},
            "bounds": [lo.tolist(), hi.tolist()],
            "camera": {"width": self.camera.width, "height": self.camera.height,
                       "fov": self.camera.fov},
        }

    def to_json_text(self) -> str:
        """The canonical on-disk text (one object per line; deterministic)."""
        return dumps(self)

    def content_hash(self) -> str:
        """SHA-256 of the canonical text (and texture images): a cache key."""
        h = hashlib.sha256(self.to_json_text().encode())
        for m in self.materials:
            if m.texture is not None and m.texture.image is not None:
                h.update(np.ascontiguousarray(m.texture.image, dtype=np.float32).tobytes())
        return h.hexdigest()[:16]

    def with_resolution(self, width: int, height: int) -> "Scene":
        from dataclasses import replace
        return replace(self, camera=self.camera.with_resolution(width, height))


# ----------------------------------------------------------------- writing
def _rnd(x: float) -> float:
    y = round(float(x), 9)
    return 0.0 if y == 0 else y


def _vec(v) -> list[float]:
    return [_rnd(x) for x in v]


def scene_to_dict(scene: Scene) -> dict:
    mats = {}
    for m in scene.materials:
        d: dict[str, Any] = {"type": m.type}
        if m.type == "diffuse":
            d["albedo"] = _vec(m.albedo)
            if m.texture is not None:
                t = m.texture
                if t.type == "checkerboard":
                    d["texture"] = {"type": "checkerboard", "color0": _vec(t.color0),
                                    "color1": _vec(t.color1), "scale": _rnd(t.scale)}
                else:
                    d["texture"] = {"type": "image", "path": t.path, "scale": _rnd(t.scale)}
        elif m.type == "mirror":
            d["reflectance"] = _vec(m.reflectance)
        else:
            d["ior"] = _rnd(m.ior)
        mats[m.name] = d
    lights = []
    for l in scene.lights:
        if l.type == "point":
            lights.append({"type": "point", "position": _vec(l.position), "intensity": _vec(l.intensity)})
        else:
            lights.append({"type": "sphere", "center": _vec(l.position), "radius": _rnd(l.radius),
                           "intensity": _vec(l.intensity)})
    objects = []
    for o in scene.objects:
        d = {"material": scene.materials[o.material].name, **o.polyhedron.to_json()}
        if o.uv is not None:
            d["uv"] = [_vec(f) for f in o.uv]
        objects.append(d)
    c = scene.camera
    return {
        "format": FORMAT, "version": VERSION, "name": scene.name,
        "camera": {"eye": _vec(c.eye), "target": _vec(c.target), "up": _vec(c.up),
                   "fov": _rnd(c.fov), "width": c.width, "height": c.height},
        "background": _vec(scene.background), "ambient": _vec(scene.ambient),
        "max_depth": scene.max_depth, "materials": mats, "lights": lights, "objects": objects,
    }


def dumps(scene: Scene) -> str:
    d = scene_to_dict(scene)
    objects = d.pop("objects")
    head = json.dumps(d, indent=2)
    body = ",\n".join("    " + json.dumps(o, separators=(",", ":")) for o in objects)
    return head[:-2] + ',\n  "objects": [\n' + body + "\n  ]\n}\n"


def save(scene: Scene, path: str | os.PathLike) -> None:
    atomic_write_text(path, dumps(scene))


# ----------------------------------------------------------------- reading
class _Reader:
    """Walks the parsed JSON keeping the field path for error messages."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, path: str, msg: str):
        raise SceneError(self.source, path, msg)

    def table(self, value, path: str, required: tuple[str, ...], optional: tuple[str, ...] = ()) -> dict:
        if not isinstance(value, dict):
            self.fail(path, f"expected an object, got {type(value).__name__}")
        for k in value:
            if k not in required and k not in optional:
                allowed = ", ".join(sorted(required + optional))
                self.fail(f"{path}.{k}" if path else k, f"unknown key (allowed: {allowed})")
        for k in required:
            if k not in value:
                self.fail(f"{path}.{k}" if path else k, "missing")
        return value

    def number(self, value, path: str, lo: float | None = None, hi: float | None = None,
               lo_open: bool = False, hi_open: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(path, f"expected a number, got {json.dumps(value)}")
        x = float(value)
        if not math.isfinite(x):
            self.fail(path, f"must be finite, got {value}")
        if lo is not None and (x < lo or (lo_open and x == lo)):
            self.fail(path, f"must be {'>' if lo_open else '>='} {lo:g}, got {x:g}")
        if hi is not None and (x > hi or (hi_open and x == hi)):
            self.fail(path, f"must be {'<' if hi_open else '<='} {hi:g}, got {x:g}")
        return x

    def integer(self, value, path: str, lo: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(path, f"expected an integer, got {json.dumps(value)}")
        if lo is not None and value < lo:
            self.fail(path, f"must be >= {lo}, got {value}")
        return int(value)

    def vector(self, value, path: str, n: int = 3, nonneg: bool = False) -> tuple[float, ...]:
        if not isinstance(value, list) or len(value) != n:
            self.fail(path, f"expected a list of {n} numbers, got {json.dumps(value)[:60]}")
        return tuple(self.number(x, f"{path}[{i}]", lo=0.0 if nonneg else None) for i, x in enumerate(value))

    def string(self, value, path: str) -> str:
        if not isinstance(value, str) or not value:
            self.fail(path, f"expected a non-empty string, got {json.dumps(value)}")
        return value


def _reject_constant(name: str):
    raise ValueError(f"{name} is not a valid JSON number")


def load(path: str | os.PathLike, validate_geometry: bool = True) -> Scene:
    """Load and validate a scene file.

    Args:
        path: the JSON file.
        validate_geometry: also check that the camera and lights lie outside
            every object and that no two polyhedra overlap (the slowest check).

    Raises:
        SceneError: naming the file and the field.
    """
    source = str(path)
    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        raise SceneError(source, "", "no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise SceneError(source, "", f"cannot read: {e}") from None
    try:
        data = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as e:
        raise SceneError(source, f"line {e.lineno} column {e.colno}", f"malformed JSON: {e.msg}") from None
    except ValueError as e:  # NaN / Infinity literals
        raise SceneError(source, "", f"malformed JSON: {e}") from None
    return from_dict(data, source, base_dir=Path(path).parent, validate_geometry=validate_geometry)


def from_dict(data: Any, source: str = "<memory>", base_dir: Path | None = None,
              validate_geometry: bool = True) -> Scene:
    r = _Reader(source)
    top = r.table(data, "", ("format", "version", "camera", "materials", "lights", "objects"),
                  ("name", "background", "ambient", "max_depth"))
    if top["format"] != FORMAT:
        r.fail("format", f"expected {FORMAT!r}, got {json.dumps(top['format'])}")
    if top["version"] != VERSION:
        r.fail("version", f"unsupported version {json.dumps(top['version'])} (this build reads {VERSION})")
    name = r.string(top.get("name", Path(source).stem), "name")

    # Camera.
    c = r.table(top["camera"], "camera", ("eye", "target", "up", "fov", "width", "height"))
    eye, target, up = (np.array(r.vector(c[k], f"camera.{k}")) for k in ("eye", "target", "up"))
    fov = r.number(c["fov"], "camera.fov", 0, 180, lo_open=True, hi_open=True)
    width = r.integer(c["width"], "camera.width", 1)
    height = r.integer(c["height"], "camera.height", 1)
    view = target - eye
    if np.linalg.norm(view) == 0:
        r.fail("camera.target", "equals camera.eye")
    if np.linalg.norm(np.cross(view, up)) <= 1e-9 * np.linalg.norm(view) * max(np.linalg.norm(up), 1e-30):
        r.fail("camera.up", "is zero or parallel to the viewing direction")
    camera = Camera(tuple(eye), tuple(target), tuple(up), fov, width, height)

    background = r.vector(top.get("background", [0, 0, 0]), "background", nonneg=True)
    ambient = r.vector(top.get("ambient", [0, 0, 0]), "ambient", nonneg=True)
    max_depth = r.integer(top.get("max_depth", 5), "max_depth", 1)

    # Materials.
    if not isinstance(top["materials"], dict) or not top["materials"]:
        r.fail("materials", "expected a non-empty object of named materials")
    materials, index = [], {}
    for mname, m in top["materials"].items():
        p = f"materials.{mname}"
        if not isinstance(m, dict) or "type" not in m:
            r.fail(p, "expected an object with a 'type'")
        kind = m["type"]
        if kind == "diffuse":
            r.table(m, p, ("type", "albedo"), ("texture",))
            tex = None
            if "texture" in m:
                tex = _texture(r, m["texture"], f"{p}.texture", base_dir)
            mat = Material(mname, "diffuse", albedo=r.vector(m["albedo"], f"{p}.albedo", nonneg=True), texture=tex)
        elif kind == "mirror":
            r.table(m, p, ("type", "reflectance"))
            mat = Material(mname, "mirror", reflectance=r.vector(m["reflectance"], f"{p}.reflectance", nonneg=True))
        elif kind == "dielectric":
            r.table(m, p, ("type", "ior"))
            mat = Material(mname, "dielectric", ior=r.number(m["ior"], f"{p}.ior", 1.0, lo_open=True))
        else:
            r.fail(f"{p}.type", f"unknown material type {json.dumps(kind)} (expected diffuse, mirror or dielectric)")
        index[mname] = len(materials)
        materials.append(mat)

    # Lights.
    if not isinstance(top["lights"], list):
        r.fail("lights", "expected a list")
    lights = []
    for i, l in enumerate(top["lights"]):
        p = f"lights[{i}]"
        if not isinstance(l, dict) or "type" not in l:
            r.fail(p, "expected an object with a 'type'")
        if l["type"] == "point":
            r.table(l, p, ("type", "position", "intensity"))
            lights.append(Light("point", r.vector(l["position"], f"{p}.position"),
                                r.vector(l["intensity"], f"{p}.intensity", nonneg=True)))
        elif l["type"] == "sphere":
            r.table(l, p, ("type", "center", "radius", "intensity"))
            lights.append(Light("sphere", r.vector(l["center"], f"{p}.center"),
                                r.vector(l["intensity"], f"{p}.intensity", nonneg=True),
                                r.number(l["radius"], f"{p}.radius", 0.0, lo_open=True)))
        else:
            r.fail(f"{p}.type", f"unknown light type {json.dumps(l['type'])} (expected point or sphere)")

    # Objects.
    if not isinstance(top["objects"], list) or not top["objects"]:
        r.fail("objects", "expected a non-empty list of polyhedra")
    objects = []
    for i, o in enumerate(top["objects"]):
        p = f"objects[{i}]"
        r.table(o, p, ("material", "vertices", "faces"), ("uv",))
        mname = o["material"]
        if not isinstance(mname, str) or mname not in index:
            r.fail(f"{p}.material", f"unknown material {json.dumps(mname)} (defined: {', '.join(index)})")
        if not isinstance(o["vertices"], list):
            r.fail(f"{p}.vertices", "expected a list of [x, y, z]")
        verts = [r.vector(v, f"{p}.vertices[{j}]") for j, v in enumerate(o["vertices"])]
        if not isinstance(o["faces"], list) or not all(
                isinstance(f, list) and all(isinstance(k, int) and not isinstance(k, bool) for k in f)
                for f in o["faces"]):
            r.fail(f"{p}.faces", "expected a list of lists of vertex indices")
        try:
            poly = Polyhedron.from_faces(verts, o["faces"])
        except PolyhedronError as e:
            r.fail(f"{p}.{e.field}", str(e))
        uv = None
        if "uv" in o:
            if not isinstance(o["uv"], list) or len(o["uv"]) != len(poly.faces):
                r.fail(f"{p}.uv", f"expected one frame [o, U, V] (9 numbers) per face ({len(poly.faces)})")
            uv = np.array([r.vector(f, f"{p}.uv[{j}]", n=9) for j, f in enumerate(o["uv"])])
        elif materials[index[mname]].texture is not None:
            uv = default_uv_frames(poly)
        objects.append(Object(poly, index[mname], uv))

    scene = Scene(name, camera, tuple(materials), tuple(lights), tuple(objects),
                  ambient, background, max_depth, source)
    if validate_geometry:
        validate_placement(scene)
    return scene


def _texture(r: _Reader, t, p: str, base_dir: Path | None) -> Texture:
    if not isinstance(t, dict) or "type" not in t:
        r.fail(p, "expected an object with a 'type'")
    if t["type"] == "checkerboard":
        r.table(t, p, ("type", "color0", "color1", "scale"))
        return Texture("checkerboard", r.vector(t["color0"], f"{p}.color0", nonneg=True),
                       r.vector(t["color1"], f"{p}.color1", nonneg=True),
                       r.number(t["scale"], f"{p}.scale", 0.0, lo_open=True))
    if t["type"] == "image":
        r.table(t, p, ("type", "path"), ("scale",))
        rel = r.string(t["path"], f"{p}.path")
        full = (base_dir or Path(".")) / rel
        scale = r.number(t.get("scale", 1.0), f"{p}.scale", 0.0, lo_open=True)
        try:
            from skimage import io as skio
            img = np.asarray(skio.imread(full))
        except FileNotFoundError:
            r.fail(f"{p}.path", f"no such image file {str(full)!r}")
        except Exception as e:  # unreadable image: report, don't trace back
            r.fail(f"{p}.path", f"cannot read image {str(full)!r}: {e}")
        if img.ndim < 2 or img.shape[0] == 0 or img.shape[1] == 0:
            r.fail(f"{p}.path", f"zero-size image {str(full)!r}")
        return Texture("image", path=rel, scale=scale, image=_srgb_to_linear_image(img))
    r.fail(f"{p}.type", f"unknown texture type {json.dumps(t['type'])} (expected checkerboard or image)")


def _srgb_to_linear_image(img: np.ndarray) -> np.ndarray:
    x = img.astype(np.float64)
    if img.dtype == np.uint8:
        x /= 255.0
    elif img.dtype == np.uint16:
        x /= 65535.0
    if x.ndim == 2:
        x = np.stack([x] * 3, axis=-1)
    x = x[..., :3]
    lin = np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)
    return lin.astype(np.float32)


def default_uv_frames(poly: Polyhedron, scale: float = 1.0) -> np.ndarray:
    """World-aligned planar frames: each face projected along its dominant axis.

    Adjacent coplanar faces (a floor of many tiles) get continuous coordinates.
    """
    frames = []
    for n in poly.planes[:, :3]:
        k = int(np.argmax(np.abs(n)))
        U, V = {0: ((0, 0, 1), (0, 1, 0)), 1: ((1, 0, 0), (0, 0, 1)), 2: ((1, 0, 0), (0, 1, 0))}[k]
        frames.append([0, 0, 0, *(np.array(U) / scale), *(np.array(V) / scale)])
    return np.array(frames, dtype=np.float64)


def validate_placement(scene: Scene) -> None:
    """Camera and lights outside every object; no two polyhedra overlapping.

    Touching is allowed (a box standing on the floor): only interiors that
    intersect deeper than a tolerance of 1e-7 of the scene size are rejected.
    """
    src = scene.source
    lo = np.array([o.polyhedron.bounds[0] for o in scene.objects])
    hi = np.array([o.polyhedron.bounds[1] for o in scene.objects])
    size = float(np.max(hi.max(0) - lo.min(0)))
    tol = 1e-7 * max(size, 1.0)

    eye = np.array(scene.camera.eye)
    inside = np.all((eye > lo) & (eye < hi), axis=1)
    for i in np.flatnonzero(inside):
        if scene.objects[i].polyhedron.contains(eye[None])[0]:
            raise SceneError(src, "camera.eye", f"lies inside objects[{i}]")
    for k, l in enumerate(scene.lights):
        c = np.array(l.position)
        near = np.all((c > lo - l.radius) & (c < hi + l.radius), axis=1)
        for i in np.flatnonzero(near):
            poly = scene.objects[i].polyhedron
            if l.type == "point":
                if poly.contains(c[None])[0]:
                    raise SceneError(src, f"lights[{k}].position", f"lies inside objects[{i}]")
            elif poly.distance(c) < l.radius:
                raise SceneError(src, f"lights[{k}]", f"sphere light (radius {l.radius:g}) intersects objects[{i}]")

    # Broad phase on bounding boxes (vectorised), narrow phase by SAT.
    n = len(scene.objects)
    for start in range(0, n, 512):
        a = slice(start, min(n, start + 512))
        ov = np.all((lo[a, None, :] < hi[None, :, :] - tol) & (hi[a, None, :] > lo[None, :, :] + tol), axis=2)
        ii, jj = np.nonzero(ov)
        for i, j in zip(ii + start, jj):
            if j <= i:
                continue
            depth = penetration(scene.objects[i].polyhedron, scene.objects[j].polyhedron)
            if depth > tol:
                raise SceneError(src, f"objects[{j}]", f"overlaps objects[{i}] (penetration {depth:.3g} m)")
