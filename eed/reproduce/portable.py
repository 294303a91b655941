"""Bit-for-bit repeats across CPUs: the floating point of an AVX2 machine on one with AVX-512.

A learning run is deterministic for a seed on one machine, but its last bits depend on the vector
instructions the CPU offers, and on this chaotic task the walks diverge from the second trial on.
Two libraries pick their code by the CPU at run time:

* NumPy dispatches some loops (e.g. sin, cos, exp of the random Fourier features, Eq. (1)'s model)
  to AVX-512 versions where the CPU has them; ``NPY_DISABLE_CPU_FEATURES`` turns them off.
* numba compiles the pMPC kernels (``eed/planner/fast.py``, with ``reassoc``) for the host CPU; with
  ``NUMBA_CPU_NAME`` and ``NUMBA_CPU_FEATURES`` it compiles for a named one instead.

``python -m eed.reproduce.portable`` prints the shell exports that make an AVX-512 machine compute
as the AVX2 VMs on which the committed rows were measured (AMD Zen 1 and Zen 3, which agree with
each other): NumPy's AVX-512 loops off, and numba's kernels for ``znver3`` with the host's features
less every AVX-512 one. ``scripts/portable.sh CMD...`` runs a command with them. Measured on an AMD
Zen 5: a lookdither run (seed 40, 0-15 mm) and a Fig. 9 attempt (seed 0, 0-10 mm,
480 s, 52 trials) repeat their Zen 3 rows exactly with these settings and do not without them.
OpenBLAS's kernel choice (``OPENBLAS_CORETYPE``) made no difference in those checks.
"""

from __future__ import annotations

NUMBA_CPU_NAME = "znver3"
"""The CPU the pMPC kernels are compiled for: the Zen 3 VM of the committed rows."""

NUMPY_DISABLED = ("X86_V4", "AVX512F", "AVX512CD", "AVX512_SKX", "AVX512_CLX", "AVX512_CNL",
                  "AVX512_ICL", "AVX512_SPR")
"""NumPy's dispatch targets that use AVX-512 (NumPy 2.4 names the group ``X86_V4``, older versions
the individual ones); disabling one the CPU lacks is allowed and does nothing."""

_AVX512_LIKE = ("avx512", "evex512", "avx10")


def without_avx512(features: str) -> str:
    """An LLVM feature string (``+avx2,+avx512f,-sse4a,...``) with every AVX-512 feature turned off
    and the rest as given."""
    out = []
    for f in (p.strip() for p in features.split(",")):
        if not f:
            continue
        if f[0] not in "+-":
            raise ValueError(f"an LLVM feature starts with + or -, got {f!r}")
        out.append("-" + f[1:] if f[0] == "+" and f[1:].startswith(_AVX512_LIKE) else f)
    return ",".join(out)


def portable_env(host_features: str | None = None) -> dict[str, str]:
    """The environment variables of a portable run (``host_features``: llvmlite's, by default)."""
    if host_features is None:
        import llvmlite.binding as ll

        host_features = ll.get_host_cpu_features().flatten()
    return {"NPY_DISABLE_CPU_FEATURES": " ".join(NUMPY_DISABLED),
            "NUMBA_CPU_NAME": NUMBA_CPU_NAME,
            "NUMBA_CPU_FEATURES": without_avx512(host_features)}


def main() -> int:
    """Print the exports (they apply to the processes started after them)."""
    for k, v in portable_env().items():
        print(f"export {k}='{v}'")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
