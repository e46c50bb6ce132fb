"""The shading model that every renderer of the project implements (DESIGN §2).

- Diffuse: ``albedo/π · Σ_lights E · V + ambient · albedo`` with ``E = I cosθ / r²``
  toward the light's centre and ``V`` its visibility (0/1 for a point light).
  A sphere light (radiance ``I / (π ρ²)``) has two models
  (:data:`SPHERE_LIGHT_MODELS`): ``exact``, ``E`` the irradiance of the whole
  sphere with the part below the horizon clipped
  (:func:`cap_projected_solid_angle`) and ``V`` the visible share of that
  irradiance (each direction weighted by its own cosine), so that ``E · V =
  ∫ V L cos θ dω``; ``paper``, the centre's ``I cos θ / r²`` times the visible
  solid-angle fraction (paper §3.2). Both are ``I cos θ / r²`` for a sphere
  wholly visible and above the horizon.
- Mirror: ``reflectance · L(reflected)``.
- Dielectric: ``F · L(reflected) + (1 − F) · L(refracted)``, exact (unpolarised)
  Fresnel, total internal reflection, exterior index 1.
- A path has at most ``max_depth`` segments (the camera ray is the first): a
  mirror or dielectric hit on the last segment contributes nothing; a miss
  returns the background. Point and sphere lights are invisible to every ray;
  a polygon light is seen on its front (:func:`emitted`), and no light
  occludes. A polygon light's ``E`` is its horizon-clipped closed form
  (:func:`.arealight.irradiance`), ``V`` the visible share of it.

:func:`radiance` runs this as a wavefront per depth (a Python loop over depths
only): all rays of a depth are traced at once, diffuse hits are shaded, and the
mirror and dielectric branches become the next depth's rays (``dr.compress``).
Renderers differ only in where they put the camera rays and how they decide
visibility (:data:`VisibilityFn`): the ray tracer traces shadow rays, the beam
tracer knows the shadow state of uniform regions.

The interface of :func:`radiance` is named (DESIGN §2): what the caller knows of the
camera rays' first hits comes in a :class:`FirstHits`, what it records of them goes
out in :class:`Records` (the textured nodes of deeper depths in :class:`TexturedNodes`).

.. note::
   Texture filtering (§2.2.2, Fig. 9): at a camera ray's first hit the
   footprint is the sample's quad ABCD (its pixel, or its sub-pixel region, a
   square of side ``spread`` on the image plane) cut from the hit face's plane:
   the texture compression is its exact area in texture space
   (:func:`pixel_quad_area`). Secondary rays use a ray cone: each carries the
   width of its footprint at its origin and its spread (radians); at a hit the
   footprint area is ``width² / |cos θ|``. The beam tracer's uniform pixels
   filter the texture over the whole pixel instead
   (:meth:`ShadingContext.pixel_texture`, ``split_texture`` in :func:`radiance`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Callable

import drjit as dr
import numpy as np

from . import accel as accel_mod
from . import arealight
from . import texture as texture_mod
from . import trace
from .common import INF, NONE, ExactSum, cat, concat, device, expand, f32, opaque3, plane_t
from .backend import Array2f, Array3f, Bool, Float, UInt32
from .grid import Grid
from .errors import one_of
from .scene import Light, Scene

DIFFUSE, MIRROR, DIELECTRIC = 0, 1, 2
KIND = {"diffuse": DIFFUSE, "mirror": MIRROR, "dielectric": DIELECTRIC}
#: How a sphere light lights a diffuse point (DESIGN §2): ``exact``, ``∫ V L cos θ dω`` over
#: the visible part of the sphere above the horizon (what the Mitsuba reference estimates);
#: ``paper``, the centre's ``I cos θ / r²`` times the visible solid-angle fraction (paper §3.2).
SPHERE_LIGHT_MODELS = ("exact", "paper")
#: Points are kept outside a sphere light by at least this factor of its radius (``sin α < 1``).
OUTSIDE = 1.0001


def validate_sphere_light(model) -> str:
    """``--sphere-light``: one of :data:`SPHERE_LIGHT_MODELS`."""
    return one_of("--sphere-light", model, SPHERE_LIGHT_MODELS)


def cap_projected_solid_angle(cos_t: Float, sin_a: Float) -> Float:
    """``∫ max(0, cos θ) dω`` over a spherical cap of half-angle α whose axis makes angle ``θ`` with
    the normal: the irradiance of a sphere of unit radiance seen under the cone α, the part
    below the horizon clipped (DESIGN §2, ``exact``).

    The projected solid angle of a set of directions is the area of its orthographic
    projection onto the tangent plane (Nusselt's analogue). The cap's rim projects to an
    ellipse of semi-axes ``sin α`` and ``sin α cos θ`` centred ``cos α sin θ`` from the
    normal's foot; the horizon projects to the unit circle. Wholly above the horizon
    (``cos θ ≥ sin α``) the area is the ellipse's, ``π sin²α cos θ``; wholly below
    (``cos θ ≤ −sin α``) it is 0; between, it is an ellipse segment plus a segment of the
    unit disk: with ``x = cot α`` and ``y = −x cot θ``,

    ``(cos θ · acos y − x sin θ √(1 − y²)) sin²α + atan(sin θ √(1 − y²) / x)``

    (J. Snyder, *Area light sources for real-time graphics*, Microsoft Research
    MSR-TR-96-11, 1996; the sphere-light illuminance of S. Lagarde and C. de Rousiers,
    *Moving Frostbite to physically based rendering*, SIGGRAPH 2014 course notes, has the
    same form). It meets the other cases continuously (``y = −1``: ``π sin²α cos θ``;
    ``y = 1``: 0); tested against numerical integration over the sphere.
    """
    sin2 = sin_a * sin_a
    sin_t = dr.safe_sqrt(1.0 - cos_t * cos_t)
    x = dr.safe_sqrt(dr.rcp(sin2) - 1.0)
    y = dr.clip(-x * cos_t / dr.maximum(sin_t, 1e-12), -1.0, 1.0)
    s = sin_t * dr.safe_sqrt(1.0 - y * y)
    part = dr.maximum((cos_t * dr.acos(y) - x * s) * sin2 + dr.atan2(s, x), 0.0)
    return dr.select(cos_t >= sin_a, math.pi * sin2 * cos_t, dr.select(cos_t <= -sin_a, 0.0, part))


def sphere_sin_alpha(light, r2: Float) -> Float:
    """``sin α = ρ / r`` of the cone a sphere light subtends from distance² ``r2`` (kept below 1)."""
    return dr.minimum(light.radius * dr.rsqrt(r2), 1.0 / OUTSIDE)


def sphere_irradiance(light: "LightValues", cos_t: Float, r2: Float) -> Float:
    """``E / I`` of an unoccluded sphere light (``exact``): ``cos θ / r²`` wholly above the horizon
    (where the sphere lights as its centre would), else :func:`cap_projected_solid_angle` ``/ (π ρ²)``."""
    sin_a = sphere_sin_alpha(light, r2)
    clipped = cap_projected_solid_angle(cos_t, sin_a) * light.inv_area
    return dr.select(cos_t >= sin_a, cos_t / r2, clipped)


def fresnel(cos_i: Float, eta: Float) -> tuple[Float, Float]:
    """Unpolarised Fresnel reflectance for a ray arriving with ``cos_i > 0``
    from the side of index 1 onto index ``eta`` (relative).

    Returns:
        ``(F, cos_t)``; ``F = 1`` and ``cos_t = 0`` under total internal reflection.
    """
    sin2_t = (1.0 - cos_i * cos_i) / (eta * eta)
    tir = sin2_t >= 1.0
    cos_t = dr.safe_sqrt(1.0 - sin2_t)
    rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    F = 0.5 * (rs * rs + rp * rp)
    return dr.select(tir, 1.0, F), dr.select(tir, 0.0, cos_t)


def reflect(d: Array3f, n: Array3f) -> Array3f:
    return d - 2.0 * dr.dot(d, n) * n


def refract(d: Array3f, n: Array3f, eta: Float, cos_i: Float, cos_t: Float) -> Array3f:
    """Refracted direction of unit ``d`` through a surface of normal ``n``
    (facing the incoming side, ``cos_i = −d·n``), relative index ``eta``."""
    return d / eta + (cos_i / eta - cos_t) * n


@dataclass
class Interface:
    """A ray meeting a glass (or mirror) face: the set-up of both branches (Fresnel, §2.1.2)."""

    n_in: Array3f   # The face normal on the ray's side (flipped from inside the glass)
    eta: Float      # Relative index across the face (inverted from inside)
    cos_i: Float    # |cos| of the angle of incidence
    F: Float        # Fresnel reflectance (1 under total internal reflection)
    cos_t: Float    # cos of the refraction angle (0 under total internal reflection)


def interface(d: Array3f, n_out: Array3f, ior: Float, in_glass: Bool) -> Interface:
    """The interface a ray of direction ``d`` meets on a face of outward normal ``n_out``.

    From inside the glass the normal faces away from the ray: it is flipped and
    ``eta`` inverted. The one set-up of the shading's branches, the ray-tree
    records and the reflection and refraction beams, so all three agree.
    """
    n_in = dr.select(in_glass, -n_out, n_out)
    eta = dr.select(in_glass, dr.rcp(ior), ior)
    cos_i = dr.abs(dr.dot(d, n_out))
    F, cos_t = fresnel(cos_i, eta)
    return Interface(n_in, eta, cos_i, F, cos_t)


def refracted(d: Array3f, itf: Interface) -> Array3f:
    """The unit refracted direction of ``d`` through ``itf``."""
    return dr.normalize(refract(d, itf.n_in, itf.eta, itf.cos_i, itf.cos_t))


#: The smallest size of the seen marks (entries, a power of two; :meth:`ShadingContext.build`): the
#: expanded reduction's copies (one per thread, 4 bytes an entry) stay small, and a scene of up to
#: this many objects compiles no kernel another has compiled.
MIN_MARKS = 1 << 14


@dataclass(frozen=True, eq=False)
class LightValues:
    """A light's numbers as the kernels see them: opaque values, not literals, so one compiled
    kernel serves every scene with lights of the same kinds (DESIGN §9, "Opaque values")."""

    position: Array3f
    intensity: Array3f
    radius: Float
    # Of the radius ρ, computed in double precision and rounded once, as literals were:
    radius2: Float      # ρ²
    inv_area: Float     # 1 / (π ρ²) (0 for a point light)
    radius_out: Float   # ρ · 1.0001: the nearest a shadow ray's origin may be to the centre
    # A polygon light (empty for the others): its corners, front normal, area and the fan's area shares.
    corners: tuple = ()
    front: Array3f | None = None
    area: Float | None = None
    cdf: tuple = ()

    @staticmethod
    def of(light: Light) -> "LightValues":
        r = float(light.radius)
        poly = {}
        if light.type == "polygon":
            _, nrm, area = arealight.polygon_frame(light.vertices)
            poly = dict(corners=tuple(opaque3(v) for v in light.vertices), front=opaque3(nrm), area=f32(area),
                        cdf=tuple(f32(x) for x in arealight.fan_cdf(light.vertices)))
        return LightValues(opaque3(light.position), opaque3(light.intensity), f32(r), f32(r * r),
                           f32(1.0 / (math.pi * r * r) if r > 0 else 0.0), f32(r * 1.0001), **poly)


@dataclass(eq=False)
class ShadingContext:
    """Everything shading needs, on the device: grid, ray accelerator, materials, lights, textures."""

    scene: Scene
    grid: Grid
    accel: accel_mod.Accel   # What rays are traced through (DESIGN §4): the grid, or Embree
    obj_material: UInt32
    mat_kind: UInt32
    mat_albedo: Float        # flat RGB
    mat_reflectance: Float   # flat RGB
    mat_ior: Float
    mat_texture: UInt32      # texture id or NONE
    face_uv: Float           # flat 9 floats per (object, face): o, U, V
    face_albedo: Float       # per (object, face): 0 on the back of a one-sided mesh piece, else 1 (DESIGN §3.1)
    textures: texture_mod.Textures | None
    lights: list                  # the scene's lights (their kinds decide the code path)
    light_values: list            # per light its LightValues (what the kernels read)
    ambient: Array3f              # opaque
    background: Array3f           # opaque
    max_depth: int
    tmin: Float              # opaque: rays start past it (a millionth of the scene's size)
    camera: tuple = ()            # eye, right, up (world): the image plane of the camera rays
    seen: UInt32 = None           # per object: 1 once a camera sample's first hit is on it
    seen_blocker: UInt32 = None   # per object: 1 once it blocked a shadow ray of a sample
    sphere_light: str = "exact"   # the model of sphere lights (SPHERE_LIGHT_MODELS)
    record_blockers: bool = True  # find and record (seen_blocker) every sample shadow ray's blocker
    blocker_log: dict | None = None  # while radiance() shades a wavefront: point light → its shadow rays' blockers

    @property
    def has_polygon_lights(self) -> bool:
        """Whether rays may see a polygon light (some in the scene, not hidden: ``Scene.hide_lights``)."""
        return not self.scene.hide_lights and any(li.type == "polygon" for li in self.lights)

    @property
    def exact(self) -> bool:
        """Sphere lights by the ``exact`` model (DESIGN §2)."""
        return self.sphere_light == "exact"

    @staticmethod
    def build(scene: Scene, grid: Grid, max_depth: int | None = None,
              sphere_light: str = "exact", accel: accel_mod.Accel | None = None,
              record_blockers: bool = True) -> "ShadingContext":
        """The context of ``scene``; rays are traced through ``accel`` (default: the grid itself);
        ``record_blockers``: find each sample shadow ray's blocker (the detection of small
        shadows), else only whether it is blocked (faster on Embree)."""
        tex, tex_ids = texture_mod.build(scene)
        # The seen marks, many terms into few entries, reduce expanded (Auto), which bakes the target's
        # size into the radiance kernel: sized to a power of two of at least MIN_MARKS, every scene
        # of up to that many objects shares the kernel (DESIGN §9, "Opaque values").
        marks = max(MIN_MARKS, 1 << max(len(scene.objects) - 1, 0).bit_length())
        size = float(np.max(scene.bounds[1] - scene.bounds[0]))
        ctx = ShadingContext(
            scene=scene, grid=grid, accel=accel if accel is not None else accel_mod.GridAccel(grid),
            obj_material=device(UInt32, scene.object_material.astype(np.uint32)),
            mat_kind=device(UInt32, np.array([KIND[m.type] for m in scene.materials], np.uint32)),
            mat_albedo=device(Float, np.array([m.albedo for m in scene.materials], np.float32).ravel()),
            mat_reflectance=device(Float, np.array([m.reflectance for m in scene.materials], np.float32).ravel()),
            mat_ior=device(Float, np.array([m.ior for m in scene.materials], np.float32)),
            mat_texture=device(UInt32, np.array([NONE if t < 0 else t for t in tex_ids], np.uint32)),
            face_uv=device(Float, scene.face_frames.astype(np.float32).ravel()),
            face_albedo=device(Float, scene.face_albedo.astype(np.float32)),
            textures=tex, lights=list(scene.lights), light_values=[LightValues.of(li) for li in scene.lights],
            ambient=opaque3(scene.ambient), background=opaque3(scene.background),
            max_depth=int(max_depth if max_depth is not None else scene.max_depth),
            tmin=f32(1e-6 * size),
            camera=_camera_axes(scene),
            seen=dr.zeros(UInt32, marks), seen_blocker=dr.zeros(UInt32, marks),
            sphere_light=validate_sphere_light(sphere_light), record_blockers=bool(record_blockers))
        return ctx

    def mark_seen(self, obj: UInt32, blockers=()) -> None:
        """Record which objects samples hit and which blocked their shadow rays (detection, §4.1).

        Reductions, not scatters: a second plain scatter into an array with one
        pending makes Dr.Jit launch the first at once, with the shadow rays it
        reads, which the kernel of the radiance then traced again (measured:
        rt 8×8 on ``cubes`` at 1024² traced the first light's shadow rays twice,
        3.1 of 12.1 s of kernels)."""
        dr.scatter_reduce(dr.ReduceOp.Max, self.seen, UInt32(1), obj, obj != NONE)
        for b in blockers if self.record_blockers else ():
            dr.scatter_reduce(dr.ReduceOp.Max, self.seen_blocker, UInt32(1), b, b != NONE)

    def seen_ids(self) -> tuple[np.ndarray, np.ndarray]:
        """Ids of the objects seen by samples, and of those that blocked a shadow ray (none when
        blockers are not recorded: ``record_blockers``)."""
        return np.flatnonzero(np.array(self.seen)), np.flatnonzero(np.array(self.seen_blocker))

    # ------------------------------------------------------------ queries
    def material(self, obj: UInt32, active) -> UInt32:
        return dr.gather(UInt32, self.obj_material, obj, active)

    def kind(self, mat: UInt32, active) -> UInt32:
        return dr.gather(UInt32, self.mat_kind, mat, active)

    def albedo(self, obj: UInt32, face: UInt32, mat: UInt32, p: Array3f, area_world: Float, cos_t: Float,
               active: Bool) -> Array3f:
        """Diffuse albedo at ``p`` (textured: filtered over a footprint of ``area_world`` / |cos θ|)."""
        a = self.plain_albedo(obj, face, mat, active)
        if self.textures is None:
            return a
        return a * self.texture(obj, face, mat, p, area_world, cos_t, active)

    def plain_albedo(self, obj: UInt32, face: UInt32, mat: UInt32, active: Bool) -> Array3f:
        """The material's albedo, untextured; black on the back of a one-sided mesh piece."""
        j = dr.gather(UInt32, self.grid.first_plane, obj, active) + face
        return dr.gather(Array3f, self.mat_albedo, mat, active) * dr.gather(Float, self.face_albedo, j, active)

    def _face_uv(self, obj: UInt32, face: UInt32, active: Bool):
        j = dr.gather(UInt32, self.grid.first_plane, obj, active) + face
        return tuple(dr.gather(Array3f, self.face_uv, 3 * j + k, active) for k in range(3))

    def textured(self, mat: UInt32, active: Bool) -> Bool:
        """Lanes whose material has a texture."""
        if self.textures is None:
            return Bool(False) & Bool(active)
        return Bool(active) & (dr.gather(UInt32, self.mat_texture, mat, active) != NONE)

    def texture(self, obj: UInt32, face: UInt32, mat: UInt32, p: Array3f, area_world: Float, cos_t: Float,
                active: Bool) -> Array3f:
        """The texture's colour at ``p`` (1 where untextured), filtered over ``area_world`` / |cos θ|."""
        if self.textures is None:
            return Array3f(1.0)
        t = dr.gather(UInt32, self.mat_texture, mat, active)
        textured = active & (t != NONE)
        o, U, V = self._face_uv(obj, face, textured)
        q = p - o
        uv = Array2f(dr.dot(q, U), dr.dot(q, V))
        area_uv = area_world / dr.maximum(dr.abs(cos_t), 1e-4) * dr.norm(dr.cross(U, V))
        c = texture_mod.lookup(self.textures, t, uv, area_uv, textured)
        return dr.select(textured, c, Array3f(1.0))

    def pixel_texture(self, obj: UInt32, face: UInt32, mat: UInt32, corners: list[Array3f], depth: list[Float],
                      active: Bool) -> Array3f:
        """The texture (1 where untextured) filtered over a whole pixel whose corner rays meet face
        ``face`` of ``obj`` at ``corners`` (A, B, C, D), at ``depth`` along the view axis
        (:func:`texture.lookup_footprint`)."""
        if self.textures is None:
            return Array3f(1.0)
        t = dr.gather(UInt32, self.mat_texture, mat, active)
        textured = active & (t != NONE)
        o, U, V = self._face_uv(obj, face, textured)
        uv = [Array2f(dr.dot(c - o, U), dr.dot(c - o, V)) for c in corners]
        c = texture_mod.lookup_footprint(self.textures, t, uv, [dr.rcp(z) for z in depth], textured)
        return dr.select(textured, c, Array3f(1.0))


def _camera_axes(scene: Scene) -> tuple:
    from .camera import Frame
    f = Frame.of(scene.camera)
    return tuple(tuple(float(x) for x in v) for v in (f.eye, f.right, f.up))


def pixel_quad_area(ctx: ShadingContext, d: Array3f, side: Float, n: Array3f, plane_d: Float,
                    active: Bool) -> Float:
    """Area of a camera sample's quad ABCD on its hit plane (the paper's texture compression, Fig. 9).

    The sample's region is the square of side ``side`` (its ray spread: pixel
    size × region size on the image plane at unit focal distance) centred on
    the ray ``d`` from the eye; its corners' rays meet the plane
    ``n · x = plane_d`` at A, B, C, D. A corner beyond the horizon makes the
    quad unbounded: the area is then infinite (the coarsest mip level).
    """
    eye, right, up = (opaque3(v) for v in ctx.camera)     # opaque: one kernel for every camera
    fwd = dr.cross(up, right)
    q = d / dr.dot(d, fwd)             # the ray's point on the image plane at unit distance
    h = side * 0.5
    dist = plane_d - dr.dot(n, eye)
    pts, ok = [], Bool(active)
    for sx, sy in ((-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)):
        dc = q + right * (sx * h) + up * (sy * h)
        t = dist / dr.dot(n, dc)
        ok &= (t > 0) & dr.isfinite(t)
        pts.append(eye + dc * t)
    area = 0.5 * dr.norm(dr.cross(pts[2] - pts[0], pts[3] - pts[1]))
    return dr.select(ok, area, INF)


#: Visibility of light ``k`` from shading points: ``fn(ctx, k, p, n, obj, key, active) -> Float``
#: (``key``: a global id of the sample, for reproducible random numbers).
VisibilityFn = Callable[..., Float]


def shadow_ray_visibility(light_samples: int = 1, seed: int = 0) -> VisibilityFn:
    """Visibility by shadow rays: one to a point light; ``K×K`` stratified over a sphere light.

    Sphere-light samples are uniform in solid angle over the cone the sphere
    subtends, one per stratum of a ``K×K`` grid over (cos θ, φ), jittered by a
    hash of the sample index, light and seed (reproducible). Under the
    ``paper`` model each visible sample counts ``1/K²`` (the solid-angle
    fraction); under ``exact`` each sample weighs its own ``L cos θ / pdf``
    (none below the horizon, no ray traced there) and the visibility is the
    visible samples' share of the weight: times the unoccluded irradiance
    (:func:`sphere_irradiance`, by :func:`direct`) a ratio estimate of
    ``∫ V L cos θ dω``, exact where all samples or none are visible, its bias
    of the order of the cosine's relative variance over the stratified samples
    (at ``K = 1``: the visible solid-angle share of the exact irradiance; DESIGN §6).
    """
    K = int(light_samples)

    def visibility(ctx: ShadingContext, k: int, p: Array3f, n: Array3f, obj: UInt32, sample: UInt32,
                   active: Bool) -> Float:
        to_c = ctx.light_values[k].position - p
        dist = dr.norm(to_c)
        w = to_c / dist
        if ctx.lights[k].type == "point" or K == 0:
            return dr.select(_free(ctx, p, w, dist, obj, active, k if ctx.lights[k].type == "point" else None),
                             1.0, 0.0)
        if ctx.lights[k].type == "polygon":
            return _polygon_visibility(ctx, k, p, n, obj, sample, active, K, seed)
        return _sphere_visibility(ctx, k, p, n, obj, sample, active, K, seed)

    return visibility


def _free(ctx: ShadingContext, p: Array3f, w: Array3f, dist: Float, obj: UInt32, active: Bool,
          point_light: int | None = None) -> Bool:
    """Whether the shadow segments from ``p`` (leaving ``obj``) along ``w`` over ``dist`` are free;
    with ``ctx.record_blockers`` their blockers are found (``Accel.occluded``) and recorded in
    ``ctx.seen_blocker`` (and, for the rays to ``point_light``, in ``ctx.blocker_log`` where
    :func:`radiance` keeps one: the ``blocker_<k>`` layers), else a yes/no is asked
    (``Accel.blocked``: one ``ray_test`` on Embree)."""
    if ctx.record_blockers:
        b = ctx.accel.occluded(p, w, dist, tmin=ctx.tmin, exclude=obj, active=active)
        ctx.mark_seen(UInt32(NONE), [dr.select(active, b, NONE)])
        if point_light is not None and ctx.blocker_log is not None:
            ctx.blocker_log[point_light] = dr.select(active, b, NONE)
        return b == NONE
    return ~ctx.accel.blocked(p, w, dist, tmin=ctx.tmin, exclude=obj, active=active)


#: Most shadow rays launched at once for sphere lights (lanes × K²).
SHADOW_BLOCK = 1 << 22


def _sphere_visibility(ctx: ShadingContext, k: int, p: Array3f, nrm: Array3f, obj: UInt32, sample: UInt32,
                       active: Bool, K: int, seed: int) -> Float:
    """Visibility of sphere light ``k`` by ``K×K`` stratified shadow rays per point
    (:func:`shadow_ray_visibility`; ``nrm``: the points' normals, read by the ``exact`` model).

    The points are expanded to ``K²`` lanes each (in blocks of at most
    :data:`SHADOW_BLOCK` lanes), traced at once and summed back.
    """
    light = ctx.light_values[k]
    n = dr.width(p)
    exact = ctx.exact
    if exact:
        nrm = dr.zeros(Array3f, n) + nrm
        tot = ExactSum(Float, n)                 # Σ cos⁺ over a point's samples, visible or not
        dr.eval(nrm)
    dr.eval(p, obj, sample, active)
    vis = ExactSum(Float, n)                     # order-independent sums: reruns give the same bytes
    per_block = max(1, SHADOW_BLOCK // (K * K))
    for start in range(0, n, per_block):
        count = min(per_block, n - start)
        lanes = expand(count, K * K)           # (point, stratum) lanes
        point = lanes.r + dr.opaque(UInt32, start)
        stratum = lanes.q
        act = dr.gather(Bool, active, point)
        pp = dr.gather(Array3f, p, point, act)
        ob = dr.gather(UInt32, obj, point, act)
        smp = dr.gather(UInt32, sample, point, act)
        to_c = light.position - pp
        dist = dr.norm(to_c)
        w = to_c / dist
        cos_max = dr.safe_sqrt(1.0 - (light.radius / dr.maximum(dist, light.radius_out)) ** 2)
        fs, ft = orthonormal_frame(w)
        a = Float(stratum // K)
        b = Float(stratum % K)
        u1 = (a + _hash01(smp, k, 2 * stratum, seed)) / K
        u2 = (b + _hash01(smp, k, 2 * stratum + 1, seed)) / K
        cos_t = 1.0 - u1 * (1.0 - cos_max)
        sin_t = dr.safe_sqrt(1.0 - cos_t * cos_t)
        phi = 2.0 * math.pi * u2
        dirn = w * cos_t + (fs * dr.cos(phi) + ft * dr.sin(phi)) * sin_t
        bq = dr.dot(dirn, to_c)                  # nearest intersection with the sphere
        t_s = bq - dr.safe_sqrt(bq * bq - (dist * dist - light.radius2))
        if exact:
            # ---- exact: each sample weighted by its own cosine; none traced below the horizon ----
            cos_n = dr.dot(dr.gather(Array3f, nrm, point, act), dirn)
            act &= cos_n > 0
            free = _free(ctx, pp, dirn, t_s, ob, act)
            vis.add(cos_n, point, act & free)
            tot.add(cos_n, point, act)
            dr.eval(*vis.parts, *tot.parts)
            continue
        vis.add(Float(1.0), point, act & _free(ctx, pp, dirn, t_s, ob, act))
        vis.eval()
    if exact:
        # The visible share of Σ cos / pdf (the pdf is uniform: it cancels).
        v, t = vis.value(), tot.value()
        return dr.select(t > 0, v / t, 0.0)
    return vis.value() / (K * K)


def _polygon_visibility(ctx: ShadingContext, k: int, p: Array3f, nrm: Array3f, obj: UInt32, sample: UInt32,
                        active: Bool, K: int, seed: int) -> Float:
    """Visibility of polygon light ``k`` by ``K×K`` stratified area-uniform points on it
    (:func:`arealight.sample_point`), one shadow ray each: ``V = Ê / E`` with ``Ê = (A / K²) Σ
    V_i cos θ_i cos θ'_i / r_i²`` the unbiased estimate of the occluded irradiance (``/ L``) and
    ``E`` the exact unoccluded one (:func:`arealight.irradiance`), so that :func:`direct`'s
    ``E · V`` is ``Ê`` itself (DESIGN §6). Expanded to ``K²`` lanes a point, as
    :func:`_sphere_visibility`."""
    light = ctx.light_values[k]
    n = dr.width(p)
    nrm = dr.zeros(Array3f, n) + nrm
    dr.eval(p, nrm, obj, sample, active)
    vis = ExactSum(Float, n)
    per_block = max(1, SHADOW_BLOCK // (K * K))
    for start in range(0, n, per_block):
        count = min(per_block, n - start)
        lanes = expand(count, K * K)
        point = lanes.r + dr.opaque(UInt32, start)
        stratum = lanes.q
        act = dr.gather(Bool, active, point)
        pp = dr.gather(Array3f, p, point, act)
        nn = dr.gather(Array3f, nrm, point, act)
        ob = dr.gather(UInt32, obj, point, act)
        smp = dr.gather(UInt32, sample, point, act)
        u1 = (Float(stratum // K) + _hash01(smp, k, 2 * stratum, seed)) / K
        u2 = (Float(stratum % K) + _hash01(smp, k, 2 * stratum + 1, seed)) / K
        q = arealight.sample_point(list(light.corners), list(light.cdf), u1, u2)
        to_q = q - pp
        dist = dr.norm(to_q)
        w = to_q / dist
        cos_r = dr.dot(nn, w)
        cos_l = -dr.dot(light.front, w)
        act &= (cos_r > 0) & (cos_l > 0)
        g = cos_r * cos_l / (dist * dist)
        vis.add(g, point, act & _free(ctx, pp, w, dist * (1.0 - 1e-6), ob, act))
        vis.eval()
    E = arealight.irradiance(list(light.corners), light.front, p, nrm)
    est = vis.value() * (light.area * (1.0 / (K * K)))
    return dr.select(E > 0, est / dr.maximum(E, 1e-30), 0.0)


def emitted(ctx: ShadingContext, o: Array3f, d: Array3f, t: Float, active: Bool) -> Array3f:
    """The radiance of the polygon lights that rays ``o + s d`` meet before ``t`` on their
    emitting front (lights are seen as in Mitsuba; DESIGN §2); a light does not occlude."""
    out = Array3f(0.0)
    for light, v in zip(ctx.lights, ctx.light_values):
        if light.type != "polygon":
            continue
        c0 = v.corners[0]
        dn = dr.dot(d, v.front)
        s = dr.dot(c0 - o, v.front) / dn
        hit = active & (dn < 0) & (s > 0) & (s < t)
        x = o + d * s
        m = len(v.corners)
        for i in range(m):
            a, b = v.corners[i], v.corners[(i + 1) % m]
            hit &= dr.dot(dr.cross(b - a, x - a), v.front) >= 0
        out += dr.select(hit, v.intensity, 0.0)
    return out


def orthonormal_frame(w: Array3f) -> tuple[Array3f, Array3f]:
    """Two unit vectors orthogonal to unit ``w`` (Duff et al. 2017)."""
    sign = dr.select(w.z >= 0, 1.0, -1.0)
    a = -1.0 / (sign + w.z)
    b = w.x * w.y * a
    return (Array3f(1.0 + sign * w.x * w.x * a, sign * b, -sign * w.x),
            Array3f(b, sign + w.y * w.y * a, -w.y))


def _hash01(sample: UInt32, k: int, j: UInt32, seed: int) -> Float:
    """A reproducible uniform number in [0, 1) from (sample, light, index, seed) (PCG hash)."""
    salt = dr.opaque(UInt32, (k * 7919 + seed * 15485863) & 0xFFFFFFFF)
    x = UInt32(sample) * 747796405 + UInt32(j) * 104729 + salt
    x = x * 747796405 + 2891336453
    word = ((x >> ((x >> 28) + 4)) ^ x) * 277803737
    word = (word >> 22) ^ word
    return Float(word >> 8) * (1.0 / 16777216.0)


def direct(ctx: ShadingContext, p: Array3f, n: Array3f, obj: UInt32, albedo: Array3f, sample: UInt32,
           visibility: VisibilityFn, active: Bool) -> Array3f:
    """Diffuse radiance ``albedo/π Σ E V + ambient · albedo`` at points ``p`` with outward normals ``n``.

    A sphere light under the ``exact`` model: ``E`` the unoccluded irradiance,
    horizon clipped (:func:`sphere_irradiance`), for every point that sees some
    of the sphere above its horizon; ``V`` the visible share of it.
    """
    E = Array3f(0.0)
    for k, (kind, light) in enumerate(zip(ctx.lights, ctx.light_values)):
        to_c = light.position - p
        r2 = dr.squared_norm(to_c)
        cos_t = dr.dot(n, to_c) * dr.rsqrt(r2)
        if kind.type == "polygon":
            # E the exact unoccluded irradiance (horizon clipped), V the visible share of it.
            Eu = arealight.irradiance(list(light.corners), light.front, p, n)
            front = active & (Eu > 0)
            V = visibility(ctx, k, p, n, obj, sample, front)
            E += dr.select(front, light.intensity * (Eu * V), 0.0)
            continue
        if kind.type == "sphere" and ctx.exact:
            front = active & (cos_t > -sphere_sin_alpha(light, r2))  # some of the sphere above the horizon
            V = visibility(ctx, k, p, n, obj, sample, front)
            E += dr.select(front, light.intensity * (sphere_irradiance(light, cos_t, r2) * V), 0.0)
            continue
        front = active & (cos_t > 0)  # back-facing: attached shadow, no shadow ray
        V = visibility(ctx, k, p, n, obj, sample, front)
        E += dr.select(front, light.intensity * (cos_t / r2) * V, 0.0)
    return albedo * (E * (1.0 / math.pi) + ctx.ambient)


@dataclass
class Rays:
    """A wavefront of rays (one lane each)."""

    o: Array3f
    d: Array3f
    weight: Array3f     # Throughput from the camera sample
    sample: UInt32      # Camera sample the ray contributes to
    inside: UInt32      # Dielectric object the ray travels in (NONE: in air)
    exclude: UInt32     # Object the ray leaves (never hit)
    cone_w: Float       # Footprint width at the origin
    spread: Float       # Footprint growth per unit distance
    key: UInt32         # Global id of the camera sample: seeds its random numbers

    FIELDS = ("o", "d", "weight", "sample", "inside", "exclude", "cone_w", "spread", "key")

    def gather(self, idx: UInt32) -> "Rays":
        """The rays ``idx``. The fields are evaluated together first: a gather evaluates its source,
        and field by field each was a kernel of its own, compiled anew for each order its inputs
        came in (DESIGN §9, "Opaque values")."""
        fields = [getattr(self, f) for f in Rays.FIELDS]
        dr.eval(*fields)
        return Rays(*[dr.gather(type(v), v, idx) for v in fields])


def _concat(parts: list[Rays]) -> Rays:
    parts = [r for r in parts if r is not None and dr.width(r.sample) > 0]
    if len(parts) == 1:
        return parts[0]
    fields = [[getattr(r, f) for r in parts] for f in Rays.FIELDS]
    dr.eval(*[v for vs in fields for v in vs])      # every part of every field in one kernel
    return Rays(*[concat(vs) for vs in fields])


# ------------------------------------------------------- the interface of radiance
@dataclass
class FirstHits:
    """What the caller already knows of the camera rays' first hits (depth 1 of :func:`radiance`).

    The beam tracer knows them in uniform regions (DESIGN §5.5): the object and
    face every corner ray hits (so ``t`` is a ray–plane intersection, no
    traversal) and each light's state there (no shadow rays). A field left
    ``None`` is not known: the camera rays are traced, the shadow rays cast.

    ``split_texture`` is not here but an argument of :func:`radiance`: it is
    no knowledge of the first hits but a choice of what to return (the texture
    apart from the radiance), for the first hits and the deeper nodes alike.
    """

    obj: UInt32 | None = None    # Per camera ray: the object it hits first (NONE: a miss); None: traced
    face: UInt32 | None = None   # Per camera ray: the face of ``obj`` it hits (read where ``obj`` is given)
    visibility: list | None = None  # Per light: V at the first hits, a VisibilityFn for depth 1, or None (traced)
    blockers: dict | None = None    # Per point light k: the blocker known at the first hits (NONE: none known),
                                    # where no shadow ray is traced (Records.blockers)

    def visibility_at(self, traced: VisibilityFn) -> VisibilityFn:
        """The visibility at the first hits: per light its known value (a ``Float``), its own
        function (called on the camera rays' lanes, in order) or, for ``None``, ``traced``."""
        if self.visibility is None:
            return traced
        known = self.visibility

        def vis(ctx_, k, *args):
            v = known[k]
            return traced(ctx_, k, *args) if v is None else v(ctx_, k, *args) if callable(v) else v
        return vis


@dataclass
class TexturedNodes:
    """The textured diffuse hits of one depth ≥ 2 of the ray trees, one lane each (``split_texture``):
    what the beam tracer needs to filter their texture over a pixel too (DESIGN §5.5)."""

    sample: UInt32      # Camera sample whose ray tree holds the node
    node: UInt32        # Heap number of the node in that tree (0: the camera ray's hit; 2i+1, 2i+2: children)
    C: Array3f          # Untextured contribution to the sample: throughput × untextured direct radiance
    T: Array3f          # The texture at the hit (the ray cone's own lookup)
    p: Array3f          # Hit point
    length: Float       # Length of the unfolded path from the camera to the hit
    obj: UInt32         # Object hit
    face: UInt32        # Its face

    @staticmethod
    def cat(parts: list["TexturedNodes"]) -> "TexturedNodes":
        """The nodes of several depths in one list (fields in declaration order)."""
        dr.eval(parts)      # every part of every field in one kernel
        return TexturedNodes(*[cat([getattr(r, f.name) for r in parts]) for f in fields(TexturedNodes)])

    def gather(self, idx: UInt32) -> "TexturedNodes":
        return TexturedNodes(*[dr.gather(type(v), v, idx) for v in (getattr(self, f.name) for f in fields(self))])


@dataclass
class Records:
    """What :func:`radiance` records beside the radiance: the camera rays' first hits (the AOVs,
    the beam tracer's object of a sub-pixel sample) and, with ``split_texture``, the textures it
    left out of the radiance (DESIGN §2, §5.5)."""

    object: UInt32 | None = None    # Per camera ray (lane of ``rays``): the object hit first (NONE: a miss)
    face: UInt32 | None = None      # Per camera ray: the face of ``object`` it hits
    t: Float | None = None          # Per camera ray: the distance to that hit (INF: a miss)
    texture: Array3f | None = None  # split_texture: per sample, its first hit's texture (1: untextured, not diffuse)
    nodes: list = field(default_factory=list)  # split_texture: per depth ≥ 2 with some, its TexturedNodes
    # ctx.record_blockers: per point light k (its index in the scene's lights), per camera sample, the
    # blocker of the shadow ray from its ray tree's first diffuse hit (_record_blockers; NONE: lit,
    # turned away, no diffuse hit); ``chosen``: 1 where the sample has its diffuse hit.
    blockers: dict | None = None
    chosen: UInt32 | None = None


def radiance(ctx: ShadingContext, rays: Rays, n_samples: int, visibility: VisibilityFn,
             first: FirstHits | None = None, split_texture: bool = False,
             stats: dict | None = None) -> tuple[Array3f, Records]:
    """Radiance of every camera sample: the ray tree traced as wavefronts per depth (DESIGN §2).

    Each depth traces its wavefront (:func:`_trace_wavefront`), adds the
    background where it misses, shades its diffuse hits (:func:`_shade`) and
    spawns the mirror and glass branches as the next depth's wavefront
    (:func:`_branches`).

    Args:
        ctx: shading context.
        rays: camera rays (depth 1); ``rays.sample`` indexes the output.
        n_samples: size of the output.
        visibility: how light visibility is decided (shadow rays, or known).
        first: what is known of the camera rays' first hits (:class:`FirstHits`;
            default: nothing, all traced).
        split_texture: leave the texture out of the first hits' albedo and
            return it in ``Records.texture`` instead. A diffuse first hit ends
            its path, so the sample's radiance is exactly ``texture · L`` (the
            beam tracer filters the texture over a uniform pixel instead).
            Deeper textured diffuse hits stay in the radiance and are listed in
            ``Records.nodes`` (:class:`TexturedNodes`), so that the beam tracer
            can filter them over the pixel too.
        stats: if given, ray counts are added to it: ``traced`` (rays that
            were traced through the accelerator), ``known`` (known-object camera rays).

    Returns:
        ``(L, records)``: ``Array3f[n_samples]``, the radiance per camera
        sample, and the :class:`Records` of the camera rays.
    """
    first = FirstHits() if first is None else first
    L = dr.zeros(Array3f, n_samples)   # depth 1: one ray a sample, no two terms meet
    deeper = None                      # depth ≥ 2: a sample's branches meet; summed exactly (DESIGN §9)
    bg = ctx.background
    stats = {} if stats is None else stats
    stats.setdefault("traced", 0)
    records = Records()
    point_lights = [k for k, li in enumerate(ctx.lights) if li.type == "point"]
    if ctx.record_blockers and point_lights:
        records.blockers = {k: dr.full(UInt32, NONE, n_samples) for k in point_lights}
        records.chosen = dr.zeros(UInt32, n_samples)
    root_key = None                    # split_texture: per sample, its camera ray's key
    for depth in range(1, ctx.max_depth + 1):
        if dr.width(rays.sample) == 0:
            break
        in_glass = rays.inside != NONE
        t, obj, face = _trace_wavefront(ctx, rays, depth, in_glass, first, stats)
        found = obj != NONE
        if depth == 1:
            records.object, records.face, records.t = obj, face, t
            ctx.mark_seen(obj)
        # ------------------------------------------------------------ miss
        deeper = _add_radiance(L, deeper, depth, rays.weight * bg, rays.sample, ~found)
        if ctx.has_polygon_lights:
            # ------------------------------------------------- lights seen
            deeper = _add_radiance(L, deeper, depth, rays.weight * emitted(ctx, rays.o, rays.d, t, Bool(True)),
                                   rays.sample, Bool(True))
        # ---------------------------------------------------------- shade
        hit = _Hit.of(ctx, rays, t, obj, face, found)
        vis = first.visibility_at(visibility) if depth == 1 else visibility
        ctx.blocker_log = {} if records.blockers is not None else None
        try:
            Ld, diffuse, root_key = _shade(ctx, rays, hit, depth, n_samples, vis, split_texture, records, root_key)
            if records.blockers is not None:
                _record_blockers(records, rays, diffuse, ctx.blocker_log, first.blockers if depth == 1 else None,
                                 depth)
        finally:
            ctx.blocker_log = None
        deeper = _add_radiance(L, deeper, depth, rays.weight * Ld, rays.sample, diffuse)
        dr.eval(L, *(deeper.parts if deeper is not None else ()),
                *((records.chosen, *records.blockers.values()) if records.blockers is not None else ()))
        if depth == ctx.max_depth:
            break
        # -------------------------------------------- specular branches
        rays = _branches(ctx, rays, hit, in_glass)
        if rays is None:
            break
    return (L if deeper is None else L + deeper.value()), records


def _record_blockers(records: Records, rays: Rays, diffuse: Bool, log: dict, known: dict | None,
                     depth: int) -> None:
    """Keep, per camera sample, the blockers of the shadow rays of its ray tree's first diffuse hit
    (``records.blockers``): the shallowest depth with one, and there the first lane (reflections are
    listed before refractions, :func:`_branches`): through mirrors the one path's, under glass the
    reflected branch's first. ``log``: per point light this depth's blockers (NONE: lit or no ray
    traced: a face turned away); ``known``: at depth 1, the blockers the caller knows where it
    traced no ray (:class:`FirstHits`)."""
    if depth == 1:
        win = diffuse                           # one camera ray a sample, each its own first
    else:
        lane = dr.arange(UInt32, dr.width(rays.sample))
        todo = diffuse & (dr.gather(UInt32, records.chosen, rays.sample) == 0)
        first = dr.full(UInt32, NONE, dr.width(records.chosen))
        dr.scatter_reduce(dr.ReduceOp.Min, first, lane, rays.sample, todo, mode=dr.ReduceMode.Local)
        win = todo & (dr.gather(UInt32, first, rays.sample) == lane)
    for k, target in records.blockers.items():
        b = log.get(k, UInt32(NONE))
        if known is not None and known.get(k) is not None:
            b = dr.select(b != NONE, b, known[k])
        dr.scatter(target, b, rays.sample, win)
    dr.scatter(records.chosen, 1, rays.sample, win)


def _trace_wavefront(ctx: ShadingContext, rays: Rays, depth: int, in_glass: Bool, first: FirstHits,
                     stats: dict) -> tuple[Float, UInt32, UInt32]:
    """``(t, obj, face)`` of each ray's nearest hit, evaluated: at depth 1 known (a ray–plane
    intersection with ``first``'s face) or traced in air; deeper, traced in air or out of the glass."""
    n = dr.width(rays.sample)
    if depth == 1 and first.obj is not None:
        obj, face = first.obj, first.face
        known = obj != NONE
        n_k, d_k = trace.plane_of(ctx.grid, obj, face, known)
        t = dr.select(known, plane_t(n_k, d_k, rays.o, rays.d), INF)
        stats["known"] = stats.get("known", 0) + n
    elif depth == 1:
        # Camera rays: in air, leaving no object (one query each, no exclusion loop).
        t, obj, face = ctx.accel.hit(rays.o, rays.d, tmin=ctx.tmin)
        stats["traced"] += n
    else:
        t_air, obj_air, face_air = ctx.accel.hit(rays.o, rays.d, tmin=ctx.tmin, exclude=rays.exclude,
                                                 active=~in_glass)
        t_glass, face_glass = trace.exit_point(ctx.grid, rays.inside, rays.o, rays.d, active=in_glass)
        t = dr.select(in_glass, t_glass, t_air)
        obj = dr.select(in_glass, rays.inside, obj_air)
        face = dr.select(in_glass, face_glass, face_air)
        stats["traced"] += n
    dr.eval(t, obj, face)
    return t, obj, face


@dataclass
class _Hit:
    """A wavefront's hits, one lane a ray: what the shading and the branches read."""

    obj: UInt32         # Object hit (NONE: a miss)
    face: UInt32        # Its face
    found: Bool         # Whether the ray hit something
    p: Array3f          # Hit point
    n_out: Array3f      # Outward normal of the face
    d_out: Float        # Offset of the face's plane (n_out · x = d_out)
    mat: UInt32         # Material of the object
    kind: UInt32        # DIFFUSE, MIRROR or DIELECTRIC
    cos_i: Float        # −d · n_out: > 0 arriving from outside
    width: Float        # The ray cone's footprint width at the hit

    @staticmethod
    def of(ctx: ShadingContext, rays: Rays, t: Float, obj: UInt32, face: UInt32, found: Bool) -> "_Hit":
        p = rays.o + rays.d * t
        n_out, d_out = trace.plane_of(ctx.grid, obj, face, found)
        mat = ctx.material(obj, found)
        kind = ctx.kind(mat, found)
        cos_i = -dr.dot(rays.d, n_out)
        width = rays.cone_w + rays.spread * t
        return _Hit(obj, face, found, p, n_out, d_out, mat, kind, cos_i, width)


def _shade(ctx: ShadingContext, rays: Rays, hit: _Hit, depth: int, n_samples: int, vis: VisibilityFn,
           split_texture: bool, records: Records, root_key: UInt32 | None) -> tuple[Array3f, Bool, UInt32 | None]:
    """The direct radiance of the diffuse hits: ``(Ld, diffuse, root_key)``, ``Ld`` without the
    weight of the ray. With ``split_texture`` the first hits' textures go to ``records.texture``
    (left out of ``Ld``), the deeper textured hits to ``records.nodes``; ``root_key``, made at
    depth 1, is each sample's camera-ray key, from which a node's heap number follows."""
    obj, face, mat, p, cos_i = hit.obj, hit.face, hit.mat, hit.p, hit.cos_i
    diffuse = hit.found & (hit.kind == DIFFUSE)
    if depth == 1:
        # Camera rays: the exact quad ABCD on the face (albedo() divides by |cos θ|).
        footprint = pixel_quad_area(ctx, rays.d, rays.spread, hit.n_out, hit.d_out, diffuse) * \
            dr.maximum(dr.abs(cos_i), 1e-4)
    else:
        footprint = hit.width * hit.width
    if split_texture:
        # direct() is linear in the albedo: shade untextured, multiply by the texture after.
        alb = ctx.plain_albedo(obj, face, mat, diffuse)
        tex = ctx.texture(obj, face, mat, p, footprint, cos_i, diffuse)
        if depth == 1:
            records.texture = dr.zeros(Array3f, n_samples) + 1.0
            dr.scatter(records.texture, tex, rays.sample, diffuse)
            root_key = dr.zeros(UInt32, n_samples)
            dr.scatter(root_key, rays.key, rays.sample)
    else:
        alb = ctx.albedo(obj, face, mat, p, footprint, cos_i, diffuse)
    Ld = direct(ctx, p, hit.n_out, obj, alb, rays.key, vis, diffuse)
    if split_texture and depth > 1:
        _record_nodes(ctx, rays, hit, depth, diffuse, Ld, tex, root_key, records)
        Ld = Ld * tex
    return Ld, diffuse, root_key


def _record_nodes(ctx: ShadingContext, rays: Rays, hit: _Hit, depth: int, diffuse: Bool, Ld: Array3f,
                  tex: Array3f, root_key: UInt32, records: Records) -> None:
    """Textured diffuse nodes of the ray tree: their untextured contribution, texture and hit, by
    heap node (keys are root · 2^(depth−1) + node, modulo 2^32), appended to ``records.nodes``."""
    nodal = diffuse & ctx.textured(hit.mat, diffuse)
    idx = dr.compress(nodal)
    if dr.width(idx):
        g = lambda v: dr.gather(type(v), v, idx)  # noqa: E731
        smp = g(rays.sample)
        node = g(rays.key) - dr.gather(UInt32, root_key, smp) * (1 << (depth - 1))
        records.nodes.append(TexturedNodes(
            sample=smp, node=node, C=g(rays.weight * Ld), T=g(tex), p=g(hit.p),
            length=g(hit.width / dr.maximum(rays.spread, 1e-30)), obj=g(hit.obj), face=g(hit.face)))


def _branches(ctx: ShadingContext, rays: Rays, hit: _Hit, in_glass: Bool) -> Rays | None:
    """The next depth's wavefront: the reflected rays of mirrors and glass, the refracted rays of
    glass (none under total internal reflection), weighted (Fresnel, DESIGN §2); ``None`` if none."""
    found, kind, mat, p, width = hit.found, hit.kind, hit.mat, hit.p, hit.width
    mirror = found & (kind == MIRROR)
    glass = found & (kind == DIELECTRIC)
    refl = dr.gather(Array3f, ctx.mat_reflectance, mat, mirror)
    ior = dr.gather(Float, ctx.mat_ior, mat, glass)
    itf = interface(rays.d, hit.n_out, ior, in_glass)
    F = itf.F
    w_refl = dr.select(mirror, refl, Array3f(F))
    d_refl = reflect(rays.d, itf.n_in)
    d_refr = refracted(rays.d, itf)
    # Reflection: leaves the object (from outside) or stays inside it.
    obj = hit.obj
    do_refl = mirror | glass
    refl_rays = Rays(p, d_refl, rays.weight * w_refl, rays.sample,
                     dr.select(in_glass, obj, NONE), dr.select(in_glass, NONE, obj), width, rays.spread,
                     rays.key * 2 + 1)
    do_refr = glass & (F < 1.0)
    refr_rays = Rays(p, d_refr, rays.weight * (1.0 - F), rays.sample,
                     dr.select(in_glass, NONE, obj), dr.select(in_glass, obj, NONE), width, rays.spread,
                     rays.key * 2 + 2)
    nxt = []
    for mask, r in ((do_refl, refl_rays), (do_refr, refr_rays)):
        idx = dr.compress(mask)
        if dr.width(idx):
            nxt.append(r.gather(idx))
    return _concat(nxt) if nxt else None


def _add_radiance(L: Array3f, deeper: ExactSum | None, depth: int, value: Array3f, sample: UInt32, active):
    """Add a depth's radiance to its samples: into ``L`` at depth 1 (one ray a sample), else into
    ``deeper``, an order-independent sum (created on first use). Returns ``deeper``."""
    if depth == 1:
        dr.scatter_reduce(dr.ReduceOp.Add, L, value, sample, active, mode=dr.ReduceMode.Local)
        return deeper
    deeper = ExactSum(Array3f, dr.width(L)) if deeper is None else deeper
    deeper.add(value, sample, active)
    return deeper
