"""Make sure Dr.Jit's LLVM backend finds libLLVM >= 17; install it on Debian.

Run by ``make setup``. Exit status 0 when a suitable libLLVM loads (after
installing Debian's ``libllvm19`` when run as root with apt-get), else 1 with a
message saying what to install.
"""

import os
import shutil
import subprocess
import sys

PROBE = ("import drjit as dr, sys; ok = dr.has_backend(dr.JitBackend.LLVM); "
         "v = dr.detail.llvm_version() if ok else (-1, -1, -1); print('.'.join(map(str, v))); "
         "sys.exit(0 if ok and v[0] >= 17 else 1)")


def probe() -> tuple[bool, str]:
    # A fresh interpreter: Dr.Jit looks for libLLVM once per process.
    r = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True)
    return r.returncode == 0, (r.stdout.strip() or "none")


def main() -> int:
    ok, version = probe()
    if ok:
        print(f"libLLVM {version}: ok")
        return 0
    if os.environ.get("BEAMTRACER_BACKEND", "llvm") == "cuda":
        return 0
    if shutil.which("apt-get") and os.geteuid() == 0:
        print(f"libLLVM {version} found; Dr.Jit needs >= 17: installing Debian's libllvm19")
        env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
        subprocess.run(["apt-get", "update", "-qq"], check=False, env=env)
        r = subprocess.run(["apt-get", "install", "-y", "-qq", "libllvm19"], env=env)
        if r.returncode == 0:
            ok, version = probe()
            if ok:
                print(f"libLLVM {version}: ok")
                return 0
    print(f"error: Dr.Jit's LLVM backend needs libLLVM >= 17 (found: {version}). Install it "
          "(Debian/Ubuntu: apt-get install -y libllvm19; macOS: brew install llvm) or set "
          "DRJIT_LIBLLVM_PATH to the path of a libLLVM.so of version 17 or newer.", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
