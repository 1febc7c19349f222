"""The machine a benchmark ran on: CPU, versions, which BLAS each library really uses, and
the BLAS thread setting; plus peak-memory readings of the current process.

Why the header matters: on a 2-core VM numpy's bundled OpenBLAS with 2 threads made dense
LAPACK 8–280× slower than with 1, and Debian's SuiteSparse links whatever the
``libblas.so.3`` alternative points at (the reference BLAS unless an optimized one is
installed), which slows SPQR and supernodal CHOLMOD. A timing without these facts cannot be
compared with another one.

How each BLAS is found:

- numpy and scipy: `threadpoolctl.threadpool_info` (the library file, its version, kernel
  and thread count as loaded in this process);
- SuiteSparse (SPQR through `sparseqr`, CHOLMOD): ``ldd`` of the `sparseqr` extension and
  of ``libspqr`` / ``libcholmod``, following the ``libblas.so.3`` symlink (Debian's
  alternatives) to the real file, confirmed by ``/proc/self/maps``;
- GTSAM: ``ldd`` of its extension; the PyPI wheel uses Eigen's built-in kernels and no
  external BLAS.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.metadata
import importlib.util
import os
import platform
import re
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

PACKAGES: tuple[str, ...] = (
    "numpy",
    "scipy",
    "gtsam",
    "sparseqr",
    "scikit-sparse",
    "threadpoolctl",
    "matplotlib",
)
"""Distributions whose versions the header reports (absent ones are shown as such)."""

BLAS_ENV_VARS: tuple[str, ...] = (
    "OPENBLAS_NUM_THREADS",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENBLAS_CORETYPE",
    "OPENBLAS_L2_SIZE",
)
"""Environment variables that change BLAS speed; reported when set, never changed here."""

DEFAULT_BLAS_THREADS = 1
"""BLAS/OpenMP threads while benchmarking: one, because on this 2-core shared VM two
OpenBLAS threads made dense LAPACK 8–280× slower, and the sparse solvers compared here are
single-threaded anyway (a fair race)."""


@dataclass(frozen=True)
class BlasUse:
    """Which BLAS one library calls, and how that was found out."""

    library: str
    """The library that calls it (``numpy``, ``SuiteSparse (SPQR, CHOLMOD)``, ``GTSAM``)."""
    blas: str
    """Human-readable implementation (``OpenBLAS 0.3.31, SkylakeX kernel``, ``reference
    BLAS (Netlib)``, ``Eigen (built in)``), or ``unknown``."""
    path: str | None = None
    """Real path of the shared library, if one is used."""
    threads: int | None = None
    """Threads it runs with now, if the library reports it (reference BLAS: 1)."""
    source: str = ""
    """How this was determined (``threadpoolctl``, ``ldd``, ``/proc/self/maps``)."""

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "library": self.library,
            "blas": self.blas,
            "path": self.path,
            "threads": self.threads,
            "source": self.source,
        }


@dataclass(frozen=True)
class MachineInfo:
    """What a benchmark header says about the machine and the software."""

    cpu_model: str
    """CPU model name from ``/proc/cpuinfo`` (or `platform.processor`)."""
    logical_cores: int
    """Logical CPUs of the machine (`os.cpu_count`)."""
    usable_cores: int
    """CPUs this process may run on (its affinity mask)."""
    memory_total_bytes: int | None
    """Physical memory [bytes] from ``/proc/meminfo``."""
    load_average: tuple[float, float, float] | None
    """1, 5 and 15 minute load averages when the header was taken: >1 on 2 cores means the
    timings shared the CPU with something else."""
    platform: str
    """Operating system and architecture (`platform.platform`)."""
    python: str
    """Python version."""
    versions: dict[str, str | None] = field(default_factory=dict)
    """Distribution name -> version, None when not installed."""
    blas: tuple[BlasUse, ...] = ()
    """BLAS in use per library."""
    blas_thread_limit: int | None = None
    """Thread limit applied with threadpoolctl while benchmarking (None: not pinned)."""
    environment: dict[str, str] = field(default_factory=dict)
    """BLAS-related environment variables that are set (see `BLAS_ENV_VARS`)."""

    def header_lines(self) -> list[str]:
        """The header as text lines (``#``-free; callers add their own prefix)."""
        mem = (
            f", {self.memory_total_bytes / 2**30:.1f} GiB RAM"
            if self.memory_total_bytes is not None
            else ""
        )
        load = (
            " load average " + " ".join(f"{v:.2f}" for v in self.load_average)
            if self.load_average is not None
            else ""
        )
        versions = ", ".join(f"{k} {v if v is not None else '-'}" for k, v in self.versions.items())
        lines = [
            f"machine: {self.cpu_model}, {self.logical_cores} logical cores "
            f"({self.usable_cores} usable){mem};{load}",
            f"platform: {self.platform}, python {self.python}",
            f"versions: {versions}",
        ]
        for use in self.blas:
            threads = f", {use.threads} thread(s)" if use.threads is not None else ""
            where = f" [{use.path}]" if use.path else ""
            lines.append(f"BLAS for {use.library}: {use.blas}{threads}{where} (via {use.source})")
        pin = (
            f"pinned to {self.blas_thread_limit} thread(s) with threadpoolctl"
            if self.blas_thread_limit is not None
            else "not pinned"
        )
        env = ", ".join(f"{k}={v}" for k, v in self.environment.items()) or "none set"
        lines.append(f"BLAS threads: {pin}; BLAS environment: {env}")
        return lines

    def header(self) -> str:
        """The header as one string of ``#``-prefixed lines."""
        return "\n".join(f"# {line}" for line in self.header_lines())

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form (field names as above)."""
        return {
            "cpu_model": self.cpu_model,
            "logical_cores": self.logical_cores,
            "usable_cores": self.usable_cores,
            "memory_total_bytes": self.memory_total_bytes,
            "load_average": list(self.load_average) if self.load_average is not None else None,
            "platform": self.platform,
            "python": self.python,
            "versions": dict(self.versions),
            "blas": [u.to_json_dict() for u in self.blas],
            "blas_thread_limit": self.blas_thread_limit,
            "environment": dict(self.environment),
        }


# --------------------------------------------------------------------------------------
# Thread pinning
# --------------------------------------------------------------------------------------


def load_numeric_libraries() -> None:
    """Import every library whose thread pool the benchmark pins.

    threadpoolctl only sees libraries already loaded into the process, so this runs before
    `pinned_blas_threads`.
    """
    for name in ("numpy", "scipy.linalg", "scipy.sparse.linalg", "sparseqr", "sksparse.cholmod"):
        with contextlib.suppress(ImportError, OSError):
            importlib.import_module(name)


@contextlib.contextmanager
def pinned_blas_threads(limit: int | None = DEFAULT_BLAS_THREADS) -> Iterator[int | None]:
    """Limit BLAS and OpenMP thread pools of the loaded libraries to ``limit`` threads.

    ``None`` leaves them alone. Yields the limit in force. The environment is not touched.
    """
    if limit is None:
        yield None
        return
    from threadpoolctl import threadpool_limits

    load_numeric_libraries()
    with threadpool_limits(limits=limit):
        yield limit


# --------------------------------------------------------------------------------------
# Detection
# --------------------------------------------------------------------------------------


def machine_info(blas_thread_limit: int | None = None) -> MachineInfo:
    """Collect the header facts now (call it inside `pinned_blas_threads` to see the limit).

    Parameters
    ----------
    blas_thread_limit : int, optional
        The limit the caller applied, recorded in the header.
    """
    load_numeric_libraries()
    try:
        load: tuple[float, float, float] | None = os.getloadavg()
    except OSError:
        load = None
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count() or 1
    return MachineInfo(
        cpu_model=_cpu_model(),
        logical_cores=os.cpu_count() or 1,
        usable_cores=usable,
        memory_total_bytes=_meminfo_bytes("MemTotal"),
        load_average=load,
        platform=platform.platform(),
        python=platform.python_version(),
        versions={name: _version(name) for name in PACKAGES},
        blas=(*_python_blas(), *_suitesparse_blas(), _gtsam_blas()),
        blas_thread_limit=blas_thread_limit,
        environment={k: os.environ[k] for k in BLAS_ENV_VARS if k in os.environ},
    )


def classify_blas(path: str) -> str:
    """Name the BLAS implementation a shared-library path belongs to.

    >>> classify_blas("/usr/lib/x86_64-linux-gnu/blas/libblas.so.3.11.0")
    'reference BLAS (Netlib)'
    """
    name = path.lower()
    for key, label in (
        ("openblas", "OpenBLAS"),
        ("blis", "BLIS"),
        ("atlas", "ATLAS"),
        ("mkl", "Intel MKL"),
        ("accelerate", "Apple Accelerate"),
    ):
        if key in name:
            return label
    if re.search(r"/blas/libblas\.so", name) or name.endswith(("libblas.so.3", "libblas.so")):
        return "reference BLAS (Netlib)"
    return "unknown"


def _cpu_model() -> str:
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown CPU"


def _meminfo_bytes(key: str) -> int | None:
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
    return None


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def _python_blas() -> list[BlasUse]:
    """numpy's and scipy's BLAS as threadpoolctl sees them."""
    from threadpoolctl import threadpool_info

    uses = []
    for info in threadpool_info():
        if info.get("user_api") != "blas":
            continue
        filepath = str(info.get("filepath", ""))
        owner = (
            "numpy"
            if "numpy" in filepath
            else "scipy"
            if "scipy" in filepath
            else Path(filepath).name
        )
        impl = str(info.get("internal_api", "unknown"))
        label = {"openblas": "OpenBLAS", "mkl": "Intel MKL", "blis": "BLIS"}.get(impl, impl)
        details = [label + (f" {info['version']}" if info.get("version") else "")]
        if info.get("architecture"):
            details.append(f"{info['architecture']} kernel")
        uses.append(
            BlasUse(
                library=owner,
                blas=", ".join(details),
                path=filepath or None,
                threads=info.get("num_threads"),
                source="threadpoolctl",
            )
        )
    return uses


def _ldd(path: str) -> dict[str, str]:
    """Library soname -> resolved path, from ``ldd`` (empty when ldd is unavailable)."""
    try:
        out = subprocess.run(
            ["ldd", path], capture_output=True, text=True, timeout=10, check=False
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return {}
    libs = {}
    for line in out.splitlines():
        m = re.match(r"\s*(\S+)\s+=>\s+(\S+)", line)
        if m and m.group(2).startswith("/"):
            libs[m.group(1)] = m.group(2)
    return libs


def mapped_libraries() -> list[str]:
    """Real paths of the shared libraries mapped into this process."""
    with contextlib.suppress(OSError):
        paths = {
            line.split()[-1]
            for line in Path("/proc/self/maps").read_text().splitlines()
            if ".so" in line and line.split()[-1].startswith("/")
        }
        return sorted(paths)
    return []


def _extension_path(module: str, stem: str) -> str | None:
    spec = importlib.util.find_spec(module)
    if spec is None or not spec.submodule_search_locations:
        return None
    for folder in spec.submodule_search_locations:
        hits = sorted(Path(folder).glob(f"{stem}*.so"))
        if hits:
            return str(hits[0])
    return None


def _suitesparse_blas() -> list[BlasUse]:
    """The BLAS that SPQR (sparseqr) and CHOLMOD (scikit-sparse) link, following Debian's
    ``libblas.so.3`` alternative to the real file."""
    library = "SuiteSparse (SPQR, CHOLMOD)"
    found = {
        module: ext
        for module, stem in (("sparseqr", "_sparseqr"), ("sksparse", "cholmod"))
        if (ext := _extension_path(module, stem)) is not None
    }
    if not found:
        return [BlasUse(library, "not installed (neither sparseqr nor scikit-sparse)", source="-")]
    libs: dict[str, str] = {}
    for ext in found.values():
        libs.update({k: v for k, v in _ldd(ext).items() if k not in libs})
    for dep in ("libspqr", "libcholmod"):
        for soname, path in list(libs.items()):
            if soname.startswith(dep):
                libs.update({k: v for k, v in _ldd(path).items() if k not in libs})
    blas_path = next((p for s, p in libs.items() if s.startswith("libblas")), None)
    source = f"ldd of the {' and '.join(found)} extensions, libspqr and libcholmod"
    if blas_path is None:
        mapped = [p for p in mapped_libraries() if re.search(r"lib(open)?blas|blis|mkl", p)]
        mapped = [p for p in mapped if "numpy" not in p and "scipy" not in p]
        if not mapped:
            return [BlasUse(library, "unknown", source=source)]
        blas_path, source = mapped[0], "/proc/self/maps"
    real = os.path.realpath(blas_path)
    mapped_real = {os.path.realpath(p) for p in mapped_libraries()}
    if real in mapped_real:
        source += ", confirmed in /proc/self/maps"
    label = classify_blas(real)
    threads = 1 if label.startswith("reference") else None
    if label.startswith("reference"):
        label += ": single-threaded, unblocked; slows SPQR and supernodal CHOLMOD"
    return [
        BlasUse(
            library,
            label,
            path=real,
            threads=threads,
            source=f"libblas.so.3 -> {real}; {source}",
        )
    ]


def _gtsam_blas() -> BlasUse:
    spec = importlib.util.find_spec("gtsam")
    if spec is None or not spec.submodule_search_locations:
        return BlasUse("GTSAM", "not installed", source="-")
    ext = _extension_path("gtsam", "gtsam")
    libs = _ldd(ext) if ext else {}
    core = next((p for s, p in libs.items() if s.startswith("libgtsam")), None)
    if core:
        libs.update(_ldd(core))
    blas = next((p for s, p in libs.items() if re.search(r"blas|mkl|blis", s)), None)
    tbb = any(s.startswith("libtbb") for s in libs)
    threading = "multi-threaded (TBB)" if tbb else "no TBB: single-threaded elimination"
    if blas:
        real = os.path.realpath(blas)
        return BlasUse("GTSAM", f"{classify_blas(real)}; {threading}", path=real, source="ldd")
    return BlasUse(
        "GTSAM",
        f"Eigen (built in, no external BLAS); {threading}",
        threads=None if tbb else 1,
        source="ldd of the gtsam extension",
    )


# --------------------------------------------------------------------------------------
# Memory of this process
# --------------------------------------------------------------------------------------


def current_rss_bytes() -> int | None:
    """Resident set size of this process now [bytes] (``VmRSS``), None off Linux."""
    return _status_bytes("VmRSS")


def peak_rss_bytes() -> int:
    """Peak resident set size of this process so far [bytes].

    ``VmHWM`` from ``/proc/self/status``; `resource.getrusage` where that is missing.
    """
    hwm = _status_bytes("VmHWM")
    if hwm is not None:
        return hwm
    import resource

    scale = 1 if sys.platform == "darwin" else 1024  # macOS reports bytes, Linux KiB
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * scale


def reset_peak_rss() -> bool:
    """Reset the peak-RSS mark to the current RSS (Linux ``clear_refs`` 5); False if refused."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        return False
    return True


def _status_bytes(key: str) -> int | None:
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
    return None
