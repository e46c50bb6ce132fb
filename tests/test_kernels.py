"""Kernels that do not depend on the configuration (DESIGN §9, "Opaque values"): a render at
another resolution or subdivision launches no kernel that is an earlier one with other constants
(a size, a camera, a level baked in as a literal). Kernels of other code (a path the data takes
only here) may be new; copies with other numbers may not."""

import dataclasses
import re

import drjit as dr
import pytest

from beamtracer import bt, catalog, raytracer

#: Numbers in the LLVM IR that are not register names (``%r12``) or types (``i32``, ``<8 x``).
_LITERAL = re.compile(r"(?<![%\w.<])(-?(?:0x[0-9a-fA-F]+|\d+(?:\.\d+)?(?:e[-+]?\d+)?))(?![\w.]| x )")


def _kernels(render) -> dict:
    """``hash → IR`` of the JIT kernels ``render`` launches."""
    dr.kernel_history_clear()
    render()
    out = {}
    for k in dr.kernel_history():
        if k.get("type") == dr.KernelType.JIT:
            ir = k.get("ir")
            out[k["hash"]] = ir.getvalue() if hasattr(ir, "getvalue") else (ir or "")
    return out


#: Kernels of at least this many lines of IR are the large ones (shading, beam tests, the light
#: fraction): those must not be compiled again. Smaller ones include the reductions into the film,
#: which bake the film's size when they expand it (DESIGN §9) and compile once per resolution.
LARGE = 500


def _code(ir: str) -> str:
    """The kernel's code, its name (a hash) and the declared alignment of its loads left out (Dr.Jit
    declares a scalar input ``align 1`` or ``align 4`` from one launch to the next, a variance of its
    own)."""
    return re.sub(r"align \d+", "align", re.sub(r"@drjit_\w+", "@kernel", ir))


def _shape(ir: str) -> str:
    """The kernel's code with its literal numbers, its name (a hash) and the declared alignment of
    its loads left out (Dr.Jit declares a scalar input ``align 1`` or ``align 4``, a variance of
    its own, apart from the constants this test is about)."""
    return _LITERAL.sub("#", _code(ir))


def _constants(ir: str) -> list:
    return _LITERAL.findall(_code(ir))


def _copies_with_other_constants(first: dict, again: dict, min_lines: int = 0) -> int:
    """The kernels of ``again`` (of at least ``min_lines`` lines) that are a kernel of ``first`` with
    other constants: the same code, other numbers."""
    seen = {}
    for ir in first.values():
        seen.setdefault(_shape(ir), set()).add(tuple(_constants(ir)))
    return sum(ir.count("\n") >= min_lines and _shape(ir) in seen and tuple(_constants(ir)) not in seen[_shape(ir)]
               for h, ir in again.items() if h not in first)


@pytest.fixture
def history():
    old = dr.flag(dr.JitFlag.KernelHistory)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    yield
    dr.kernel_history_clear()
    dr.set_flag(dr.JitFlag.KernelHistory, old)


def test_the_ray_tracer_compiles_nothing_for_a_new_size_or_subdivision(load_scene, history):
    s = load_scene("tiny_boxes")
    first = _kernels(lambda: raytracer.render(s.with_width(24), raytracer.RTSettings(subdiv=4), progress=False))
    again = _kernels(lambda: raytracer.render(s.with_width(37), raytracer.RTSettings(subdiv=2), progress=False))
    new = {_code(ir) for ir in again.values()} - {_code(ir) for ir in first.values()}
    assert not new, f"{len(new)} kernels new at 37 px, 2×2"


@pytest.mark.parametrize("scene", ["tiny_boxes", "tiny_effects"])
def test_the_beam_tracer_bakes_no_size_into_its_kernels(load_scene, history, scene):
    """Another resolution and subdivision of the same scene: no new kernel is an old one with
    other constants (``tiny_effects``: mirror, glass, a sphere light, textures)."""
    s = load_scene(scene)
    first = _kernels(lambda: bt.render(s.with_width(32), bt.BTSettings(subdiv=4), progress=False))
    again = _kernels(lambda: bt.render(s.with_width(30), bt.BTSettings(subdiv=2), progress=False))
    assert _copies_with_other_constants(first, again, LARGE) == 0, _what_differs(first, again)


def _other_numbers(s):
    """``s`` with every number a scene gives the kernels changed: its camera moved, its lights
    moved, brightened and grown, its ambient term and background, and (``tiny_boxes``: another
    seed) its objects, hence its bounds, grid, ray offsets and background plane."""
    if s.name == "tiny_boxes":
        s = dataclasses.replace(catalog.tiny_boxes(seed=8), name=s.name)
    lights = tuple(dataclasses.replace(li, position=tuple(x + 0.3 for x in li.position),
                                       intensity=tuple(1.7 * x for x in li.intensity),
                                       radius=li.radius * 1.2) for li in s.lights)
    camera = dataclasses.replace(s.camera, eye=tuple(x + 0.05 for x in s.camera.eye))
    return dataclasses.replace(s, camera=camera, lights=lights, ambient=(0.02, 0.03, 0.04),
                               background=(0.3, 0.2, 0.1))


@pytest.mark.parametrize("scene", ["tiny_boxes", "tiny_effects"])
def test_the_beam_tracer_bakes_no_scene_number_into_its_kernels(load_scene, history, scene):
    """Another scene of the same kinds at the same size: no large new kernel is an old one with
    other constants (a light's position, the grid's bounds, a tolerance baked in)."""
    s = load_scene(scene).with_width(32)
    first = _kernels(lambda: bt.render(s, bt.BTSettings(subdiv=4), progress=False))
    again = _kernels(lambda: bt.render(_other_numbers(s), bt.BTSettings(subdiv=4), progress=False))
    assert _copies_with_other_constants(first, again, LARGE) == 0, _what_differs(first, again)


def test_the_texture_footprint_bakes_no_camera(history):
    """The texture footprint (``shading.pixel_quad_area``) under two cameras launches the same
    kernel: the camera's axes reach it as values (they were literals once: a textured scene's
    three shading kernels of 1,600–2,200 lines compiled again for every camera)."""
    import types

    from beamtracer import shading
    from beamtracer.backend import Array3f, Bool, Float

    def run(eye):
        ctx = types.SimpleNamespace(camera=(eye, (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)))
        d = Array3f(dr.linspace(Float, -0.2, 0.2, 64), Float(0.1), Float(-1.0))
        area = shading.pixel_quad_area(ctx, d, Float(0.01), Array3f(0.0, 1.0, 0.0), Float(-1.0), Bool(True))
        return lambda: dr.eval(area)
    first = _kernels(run((0.0, 1.0, 5.0)))
    again = _kernels(run((0.3, 1.2, 4.0)))
    assert first and set(again) <= set(first), _what_differs(first, again)


def _what_differs(first: dict, again: dict) -> str:
    """The first lines where each copy differs from its original (the failure's message)."""
    by_shape = {_shape(ir): ir for ir in first.values()}
    out = []
    for h, ir in again.items():
        old = by_shape.get(_shape(ir))
        if h in first or old is None or ir.count("\n") < LARGE or _constants(old) == _constants(ir):
            continue
        diff = [(a.strip()[:90], b.strip()[:90]) for a, b in zip(old.splitlines(), ir.splitlines())
                if a != b and "define void" not in a]
        out.append(f"{h[:8]}: {diff[:2]}")
    return "\n".join(out)


def test_the_copy_finder_finds_a_baked_size(history):
    """The check can fail: a size used as a literal makes a copy with another constant."""
    from beamtracer.backend import UInt32
    def run(w):
        return lambda: dr.eval(dr.arange(UInt32, 64) // w + 1)
    first, again = _kernels(run(7)), _kernels(run(9))
    assert _copies_with_other_constants(first, again) == 1
    opaque = _kernels(lambda: dr.eval(dr.arange(UInt32, 64) // dr.opaque(UInt32, 11) + 1))
    assert _copies_with_other_constants(_kernels(lambda: dr.eval(dr.arange(UInt32, 64) // dr.opaque(UInt32, 5) + 1)),
                                        opaque) == 0


#: A load Dr.Jit declares ``align 1`` (but a scalar byte's, a mask's, aligned by nature): its input is
#: a numpy buffer mapped as it is, off a packet's alignment (numpy aligns to 16 bytes), so the same
#: kernel's text changes by chance.
_UNALIGNED = re.compile(r"= load (?!i8,)[^\n]*, align 1,")


@pytest.mark.parametrize("scene", ["tiny_boxes", "tiny_effects"])
def test_no_kernel_reads_an_unaligned_buffer(load_scene, history, scene):
    """Every array a render's kernels read is in aligned memory (``common.device``, ``aligned``):
    a numpy buffer mapped as it is made a kernel ``align 1`` or ``align 32`` by chance, two texts
    of one kernel, and the second was compiled again (``tiny_effects``: textures, a sphere light)."""
    s = load_scene(scene).with_width(24)
    ks = _kernels(lambda: bt.render(s, bt.BTSettings(subdiv=2), progress=False))
    bad = [h[:8] for h, ir in ks.items() if _UNALIGNED.search(ir)]
    assert not bad, f"{len(bad)} of {len(ks)} kernels read an unaligned input: {bad[:5]}"


def test_the_unaligned_check_finds_a_mapped_buffer(history):
    """The check can fail: a numpy buffer 16 bytes off alignment, mapped as it is, is read ``align 1``;
    through ``common.aligned`` it is not."""
    import numpy as np

    from beamtracer.backend import UInt32
    from beamtracer.common import ALIGN, aligned
    raw = np.zeros(64 * 4 + ALIGN, np.uint32)
    start = (-raw.ctypes.data % ALIGN) // 4 + 4           # 16 bytes past an aligned address
    off = raw[start:start + 64]

    def run(a):
        return lambda: dr.eval(UInt32(a) * 3 + 1)
    assert any(_UNALIGNED.search(ir) for ir in _kernels(run(off)).values())
    assert not any(_UNALIGNED.search(ir) for ir in _kernels(run(aligned(off))).values())


def test_a_lone_lane_shares_the_kernel_of_many(history):
    """A wavefront of one lane is a kernel of its own (every input a scalar); ``common.two_lanes``
    repeats the lane, and the kernel is that of any other width."""
    from beamtracer.backend import Float, UInt32
    from beamtracer.common import device, two_lanes
    import numpy as np
    table = device(Float, np.arange(8, dtype=np.float32))

    def run(idx):
        return lambda: dr.eval(dr.gather(Float, table, idx) * 2 + 1)
    many = _kernels(run(device(UInt32, np.array([1, 5, 2], np.uint32))))
    lone = _kernels(run(device(UInt32, np.array([3], np.uint32))))
    assert set(lone).isdisjoint(many)
    assert set(_kernels(run(two_lanes(device(UInt32, np.array([3], np.uint32)))))) <= set(many)
