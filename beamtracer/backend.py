"""The Dr.Jit backend, chosen in one place.

Every module of the project takes its array types from here and never imports
``drjit.llvm`` or ``drjit.cuda`` itself, so the same code runs on either
backend. The choice is made once per process, on first import, from the
environment variable ``BEAMTRACER_BACKEND`` (``llvm``, the default, or
``cuda``); the command line sets it from ``--backend`` before importing the
renderers.

.. note::
   Dr.Jit's LLVM backend needs libLLVM >= 17. Older libraries load, but abort
   the process on the first kernel that uses ``fminimum`` ("LLVM ERROR: Cannot
   select"), so :func:`check` refuses them up front with a message instead.
"""

from __future__ import annotations

import os

import drjit as dr

from .errors import BackendError

#: Oldest libLLVM major version that Dr.Jit 1.5 compiles every kernel with.
MIN_LLVM = 17

NAME = os.environ.get("BEAMTRACER_BACKEND", "llvm").strip().lower()
if NAME not in ("llvm", "cuda"):
    raise BackendError(
        f"BEAMTRACER_BACKEND={NAME!r}: unknown backend (expected 'llvm' or 'cuda')")

if NAME == "cuda":
    import drjit.cuda as _B
    JIT_BACKEND = dr.JitBackend.CUDA
    MITSUBA_VARIANT = "cuda_ad_rgb"
else:
    import drjit.llvm as _B
    JIT_BACKEND = dr.JitBackend.LLVM
    MITSUBA_VARIANT = "llvm_ad_rgb"

Bool = _B.Bool
Float = _B.Float
Int32 = _B.Int32
UInt32 = _B.UInt32
UInt64 = _B.UInt64
Int64 = _B.Int64
Float64 = _B.Float64
Array2f = _B.Array2f
Array3f = _B.Array3f
Array4f = _B.Array4f
Array2u = _B.Array2u
Array3i = _B.Array3i
Array3u = _B.Array3u
Array4u = _B.Array4u
Matrix3f = _B.Matrix3f
TensorXf = _B.TensorXf
TensorXu = _B.TensorXu

_checked = False


def check() -> None:
    """Make sure the chosen backend can compile kernels; raise otherwise.

    Raises:
        BackendError: one line saying what was found, what to install, and
            how to point Dr.Jit at another library (``DRJIT_LIBLLVM_PATH``).
    """
    global _checked
    if _checked:
        return
    if NAME == "llvm":
        found = dr.has_backend(dr.JitBackend.LLVM)
        version = tuple(dr.detail.llvm_version()) if found else (-1, -1, -1)
        path = os.environ.get("DRJIT_LIBLLVM_PATH", "the system default libLLVM")
        if not found or version[0] < MIN_LLVM:
            have = ("no usable libLLVM" if not found
                    else f"libLLVM {'.'.join(map(str, version))}")
            raise BackendError(
                f"Dr.Jit found {have} (from {path}); the LLVM backend needs "
                f"libLLVM >= {MIN_LLVM}: install it (Debian: apt-get install -y "
                f"libllvm19) or set DRJIT_LIBLLVM_PATH to a libLLVM.so of "
                f"version {MIN_LLVM} or newer")
    elif not dr.has_backend(dr.JitBackend.CUDA):
        raise BackendError(
            "Dr.Jit found no CUDA device or driver; run with --backend llvm "
            "(the default) or on a machine with an NVIDIA GPU and driver")
    _checked = True


def describe() -> dict:
    """The backend as recorded beside every result."""
    info = {"backend": NAME, "drjit": dr.__version__}
    if NAME == "llvm" and dr.has_backend(dr.JitBackend.LLVM):
        info["libllvm"] = ".".join(map(str, dr.detail.llvm_version()))
    return info
