"""The process settings the suite's entry points apply (the `sd` CLI, `train()`, the bench
subprocesses, the scripts), measured on the 2-core dev machine (BENCHMARKS.md). Importing
`sd` changes nothing in the process; `configure_process()` does, once, and only where a
user has not chosen otherwise:

    MUJOCO_GL=egl (+ PYOPENGL_PLATFORM=egl)
        headless rendering (Mesa llvmpipe on CPU machines); sd.envs sets this default too,
        since MuJoCo reads it when it is first imported.
    OMP_WAIT_POLICY=PASSIVE
        OpenMP threads that spin while waiting for a descheduled team mate make every
        parallel op wait for a whole time slice on a shared machine: at load ~3 an S update
        took 40-45 s with the default policy and 17-19 s with PASSIVE, one policy step
        187 ms vs 3.9 ms. OpenMP reads it when torch is first imported, so it only takes
        effect in a process that calls this before importing torch. On a machine a run has
        to itself, OMP_WAIT_POLICY=ACTIVE is faster for small models.
    glibc malloc tuning (sd.malloc; SD_MALLOC_TUNE=0 leaves glibc's defaults)
        large freed blocks are reused instead of page-faulted afresh every update (1.13x at
        size S); takes effect whenever it is called.

Also here: `load_file_module` and `load_sibling`, how code under baselines/ and scripts/
(folders, not packages) is loaded by path, by the suite and by those files themselves.
"""
from __future__ import annotations

import os
import sys

_applied: dict | None = None


def load_file_module(name: str, path):
    """The Python file `path` imported as module `name` (once; sys.modules holds it under
    that name, which dataclasses and pickle look modules up by). A file that fails to
    import leaves no half-made module behind."""
    import importlib.util

    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        try:
            spec.loader.exec_module(module)
        except BaseException:
            del sys.modules[name]
            raise
    return sys.modules[name]


def load_sibling(anchor, name: str, module_name: str | None = None):
    """The file `name`.py in the folder of the file `anchor` (pass `__file__`), loaded by
    path as module `module_name` (default `name`): how a file of a baseline folder or of
    scripts/ loads the files beside it without putting its folder on sys.path (where a
    `train.py` of one folder would shadow another's)."""
    from pathlib import Path

    path = Path(anchor).resolve().parent / f"{name}.py"
    loaded = sys.modules.get(module_name or name)
    if loaded is not None and Path(getattr(loaded, "__file__", None) or "").resolve() != path:
        raise ImportError(f"module {module_name or name!r} is already {getattr(loaded, '__file__', loaded)!r}, "
                          f"not {path}: pass load_sibling a module_name of its own")
    return load_file_module(module_name or name, path)


def configure_process() -> dict:
    """Apply the settings above (idempotent); returns what is in force, for provenance."""
    global _applied
    if _applied is None:
        from sd import malloc

        os.environ.setdefault("MUJOCO_GL", "egl")
        if os.environ["MUJOCO_GL"] == "egl":
            os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
        torch_loaded = "torch" in sys.modules
        os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
        _applied = {"MUJOCO_GL": os.environ["MUJOCO_GL"],
                    "OMP_WAIT_POLICY": os.environ["OMP_WAIT_POLICY"],
                    # OpenMP read its policy when torch loaded: before this call it may differ
                    "omp_policy_set_before_torch": not torch_loaded,
                    "malloc_tuned": malloc.tune()}
    return dict(_applied)


# CPU flags (/proc/cpuinfo) with native bf16 matrix arithmetic. Without them oneDNN emulates
# bf16: the `cpu`-preset update took 22.4 s in bf16 against 1.22 s in fp32 on an AVX2-only
# AMD EPYC (Zen 3); on the Xeon with AMX, bf16 made size S 1.6-2.2x faster (BENCHMARKS.md).
FAST_BF16_FLAGS = ("amx_bf16", "avx512_bf16")


def _cpuinfo_value(key: str, cpuinfo: str) -> str | None:
    """The value of the first `key : value` line of /proc/cpuinfo, None where absent."""
    try:
        with open(cpuinfo) as f:
            for line in f:
                if line.startswith(key):
                    return line.partition(":")[2].strip()
    except OSError:
        pass
    return None


def cpu_flags(cpuinfo: str = "/proc/cpuinfo") -> set[str]:
    """The CPU's feature flags (empty where /proc/cpuinfo is not readable)."""
    return set((_cpuinfo_value("flags", cpuinfo) or "").split())


def cpu_model(cpuinfo: str = "/proc/cpuinfo") -> str | None:
    """The CPU's model name ("AMD EPYC", "Intel(R) Xeon(R) ..."), None where unknown."""
    return _cpuinfo_value("model name", cpuinfo) or None


# The flags that pick which kernels a CPU runs (oneDNN / MKL / ATen dispatch): two machines
# with different sets compute the same run to different last digits (RESULTS.md,
# "Reproducibility").
VECTOR_FLAGS = ("sse4_2", "avx", "avx2", "fma", "f16c", "avx512f", "avx512dq", "avx512bw",
                "avx512vl", "avx512_vnni", "avx512_bf16", "avx512_fp16", "amx_tile", "amx_bf16",
                "amx_int8")


def cpu_facts(cpuinfo: str = "/proc/cpuinfo") -> dict:
    """The CPU as its numerics depend on it: model name, vendor, family and model numbers,
    the vector-instruction flags among VECTOR_FLAGS, and those with native bf16."""
    flags = cpu_flags(cpuinfo)
    return {"model": cpu_model(cpuinfo), "vendor": _cpuinfo_value("vendor_id", cpuinfo),
            "family": _cpuinfo_value("cpu family", cpuinfo),
            "model_number": _cpuinfo_value("model\t", cpuinfo),     # not "model name"
            "vector_flags": [f for f in VECTOR_FLAGS if f in flags],
            "fast_bf16": sorted(set(FAST_BF16_FLAGS) & flags)}


def torch_numerics() -> dict:
    """How this torch computes on the CPU: the ATen kernel level it dispatches to, and the
    build's BLAS, LAPACK, MKL, oneDNN and OpenMP (from torch.__config__.show())."""
    import torch

    shown = torch.__config__.show()
    lines = [line.strip(" -") for line in shown.splitlines()]
    pick = lambda *words: next((ln for ln in lines if any(w in ln for w in words)), None)  # noqa: E731
    settings = dict(item.strip().partition("=")[::2] for item in
                    (pick("Build settings:") or "").partition(":")[2].split(", ") if "=" in item)
    return {"torch": torch.__version__, "torch_commit": settings.get("COMMIT_SHA"),
            "cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "blas": settings.get("BLAS_INFO"), "lapack": settings.get("LAPACK_INFO"),
            "mkl": pick("Math Kernel Library"), "onednn": pick("MKL-DNN", "oneDNN"),
            "openmp": pick("OpenMP"), "mkldnn_enabled": torch.backends.mkldnn.is_available()}


def slow_bf16_warning(device: str, precision: str, flags: set[str] | None = None) -> str | None:
    """One line to print when bf16 is asked for on a CPU without native bf16, else None.
    (A CPU whose flags cannot be read gets no warning.)"""
    if device != "cpu" or precision != "bf16":
        return None
    flags = cpu_flags() if flags is None else flags
    if not flags or any(f in flags for f in FAST_BF16_FLAGS):
        return None
    return ("warning: --precision bf16 on a CPU without " + " or ".join(FAST_BF16_FLAGS)
            + ": bf16 is emulated here and runs many times slower than fp32 "
              "(~18x at size cpu on an AVX2-only CPU, BENCHMARKS.md); use fp32")
