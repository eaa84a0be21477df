"""Write the fixture of `ddot` results that peerrl's summation-order tests compare against.

Usage: blas_dot_fixture.py OUT_FILE [KERNEL ...]

NumPy's wheels carry one OpenBLAS built for several cores, and `np.dot` of float64 vectors runs
the `ddot` kernel OpenBLAS's dispatch picks for the machine. Each kernel is also exported under
its own name (`ddot_k_HASWELL`, `ddot_k_SKYLAKEX`, ...), so this script calls each one named
(by default every kernel whose instructions this CPU has) directly on the same vectors and
records the results bit for bit. It changes no environment variable: the kernel a process picks
is left alone, and a kernel this CPU cannot run is skipped with a note, so an AVX2 machine
writes no SkylakeX column and an AVX-512 machine writes all of them.

The vectors come from a fixed seed, with magnitudes spread over six decades so that every
change of summation order shows in the last bits. The file lists, per case, the length, the two
vectors and one result per kernel, every float as its 16 hexadecimal IEEE-754 digits.
"""

import ctypes
import sys
from pathlib import Path

import numpy as np

KERNELS = {
    "SkylakeX": ("SKYLAKEX", {"avx512f", "avx512vl"}),
    "Haswell": ("HASWELL", {"avx2", "fma"}),
    "Sandybridge": ("SANDYBRIDGE", {"avx"}),
}
LENGTHS = list(range(1, 41)) + [47, 63, 64, 65, 96, 127, 128, 129, 200]


def openblas():
    libs = sorted((Path(np.__file__).parent.parent / "numpy.libs").glob("libscipy_openblas*.so"))
    if not libs:
        sys.exit("no OpenBLAS library beside numpy (numpy.libs/libscipy_openblas*.so)")
    return ctypes.CDLL(str(libs[0]))


def cpu_flags():
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("flags"):
            return set(line.split(":", 1)[1].split())
    return set()


def hex_bits(value):
    return np.float64(value).view(np.uint64).item().to_bytes(8, "big").hex()


def main():
    out = Path(sys.argv[1])
    wanted = sys.argv[2:] or list(KERNELS)
    lib, flags = openblas(), cpu_flags()
    kernels = {}
    for name in wanted:
        symbol, needs = KERNELS[name]
        if not needs <= flags:
            print(f"skipping {name}: this CPU lacks {sorted(needs - flags)}", file=sys.stderr)
            continue
        function = getattr(lib, f"ddot_k_{symbol}")
        function.restype = ctypes.c_double
        function.argtypes = [ctypes.c_int64, ctypes.c_void_p, ctypes.c_int64, ctypes.c_void_p, ctypes.c_int64]
        kernels[name] = function
    rng = np.random.default_rng(20261217)
    lines = [
        "# ddot results of the kernels of NumPy's OpenBLAS, by scripts/blas_dot_fixture.py",
        f"# numpy {np.__version__}; columns: " + " ".join(kernels),
        "kernels " + " ".join(kernels),
    ]
    for n in LENGTHS:
        x = rng.standard_normal(n) * 10.0 ** rng.uniform(-3, 3, n)
        y = rng.standard_normal(n) * 10.0 ** rng.uniform(-3, 3, n)
        x, y = np.ascontiguousarray(x), np.ascontiguousarray(y)
        results = [kernel(n, x.ctypes.data, 1, y.ctypes.data, 1) for kernel in kernels.values()]
        lines.append(f"case {n}")
        lines.append("x " + " ".join(hex_bits(v) for v in x))
        lines.append("y " + " ".join(hex_bits(v) for v in y))
        lines.append("dot " + " ".join(hex_bits(v) for v in results))
    out.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
