"""Where numba keeps flrs_core's compiled kernels: one folder per version of the source,
the same folder wherever the package is installed.

Imported by the kernel modules before their first ``@njit(cache=True)``.  It puts
:class:`KernelCacheLocator` first in numba's list of cache locators, for the functions
defined in this package only.  The folder is

    <root>/kernels-<hash of the package's source, numba and Python versions>

(the hash covers the files that define compiled functions and the package modules they
import), with ``<root>`` the first of ``$FLRS_CACHE_DIR``, ``$NUMBA_CACHE_DIR``,
``$XDG_CACHE_HOME/flrs`` and ``~/.cache/flrs``.  An editable install, a pip install and a
colcon install of the same source therefore share one compiled copy, and a changed file
(also one a kernel only inlines from) starts a new folder.  numba itself still checks
the CPU and the signature of every entry it loads.  See docs/design.md, "Compiled
kernels", for why.
"""

from __future__ import annotations

import hashlib
import os
import re
import sys
from pathlib import Path

import numba
from numba.core import caching, config

PACKAGE_DIR = Path(__file__).resolve().parent


#: ``from .x import a, b`` and ``from .x import (a, b, ...)`` over several lines (the form
#: ruff gives a long import); ``from . import a, b`` names modules.
_RELATIVE_IMPORT = re.compile(r"^\s*from \.(\w*) import (\([^)]*\)|[\w, ]+)", re.MULTILINE)


def _imported_names(text: str) -> list[str]:
    """The names of one import's list (``(a, b as c,  # comment\n d)`` -> a, b, d)."""
    text = re.sub(r"#[^\n]*", "", text).strip("()")
    return [n.split()[0] for n in text.split(",") if n.strip()]


def kernel_sources(package_dir: Path = PACKAGE_DIR) -> list[Path]:
    """The package's top-level files that define compiled functions (they mention
    ``njit``), and every package module they import, recursively."""
    texts = {p.stem: p.read_text(encoding="utf-8") for p in package_dir.glob("*.py")}
    todo = [name for name, text in texts.items() if "njit" in text]
    found: set[str] = set()
    while todo:
        name = todo.pop()
        if name in found or name not in texts:
            continue
        found.add(name)
        for module, names in _RELATIVE_IMPORT.findall(texts[name]):
            todo.extend([module] if module else _imported_names(names))
    return sorted(package_dir / f"{name}.py" for name in found)


def source_hash(package_dir: Path = PACKAGE_DIR) -> str:
    """16 hex digits over :func:`kernel_sources` (names and contents), numba's version
    and Python's ``major.minor``."""
    h = hashlib.sha256()
    h.update(f"numba {numba.__version__} python {sys.version_info[:2]}".encode())
    for path in kernel_sources(package_dir):
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:16]


SOURCE_HASH = source_hash()


def cache_root() -> Path | None:
    """The folder that holds one ``kernels-*`` folder per source version, or None when
    no candidate can be named (no variable set and no home folder)."""
    for name in ("FLRS_CACHE_DIR", "NUMBA_CACHE_DIR"):
        if os.environ.get(name):
            return Path(os.environ[name]).expanduser()
    if os.environ.get("XDG_CACHE_HOME"):
        return Path(os.environ["XDG_CACHE_HOME"]) / "flrs"
    try:
        return Path.home() / ".cache" / "flrs"
    except RuntimeError:  # no home folder can be determined
        return None


def cache_dir() -> Path | None:
    """This source version's kernel folder (it may not exist yet)."""
    root = cache_root()
    return None if root is None else root / f"kernels-{SOURCE_HASH}"


def cached_index_count() -> int:
    """How many compiled functions the folder already indexes (0: a start will compile)."""
    path = cache_dir()
    return 0 if path is None or not path.is_dir() else len(list(path.glob("*.nbi")))


class KernelCacheLocator(caching._CacheLocator):
    """numba cache locator for the functions of flrs_core: :func:`cache_dir`, stamped
    with :data:`SOURCE_HASH` instead of the file's own hash."""

    def __init__(self, py_func, py_file):
        self._lineno = py_func.__code__.co_firstlineno
        self._path = str(cache_dir())

    def get_cache_path(self):
        return self._path

    def get_source_stamp(self):
        return SOURCE_HASH

    def get_disambiguator(self):
        return str(self._lineno)

    @classmethod
    def from_function(cls, py_func, py_file):
        try:
            if Path(py_file).resolve().parent != PACKAGE_DIR or cache_dir() is None:
                return None
        except OSError:
            return None
        self = cls(py_func, py_file)
        try:
            self.ensure_cache_path()
        except OSError:  # not writable: numba's own locators are tried next
            return None
        return self


def install() -> bool:
    """Put :class:`KernelCacheLocator` first, unless the user chose numba's locators with
    ``NUMBA_CACHE_LOCATOR_CLASSES``.  Returns whether it is installed."""
    if getattr(config, "CACHE_LOCATOR_CLASSES", None):
        return False
    impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl  # 0.68: public
    classes = impl._locator_classes
    if KernelCacheLocator not in classes:
        classes.insert(0, KernelCacheLocator)
    return True


INSTALLED = install()


#: The modules whose compiled functions :func:`dispatchers` lists (the exact solver's
#: kernel is five files: layout, frame arithmetic, per-grasp tables, Newton, entries;
#: wrench_capacity's is one).
KERNEL_MODULES = (
    "_flrs_kernel",
    "_capacity_kernel",
    "_model_layout",
    "_frame_kernel",
    "_grasp_kernel",
    "_dual_kernel",
    "_result_pages",
    "_many_kernel",
)


def dispatchers() -> list:
    """Every compiled function of the kernel modules that are imported (numba
    dispatchers), the explicitly typed dual Newton entry included."""
    from numba.core.dispatcher import Dispatcher

    found = []
    for name in KERNEL_MODULES:
        module = sys.modules.get(f"flrs_core.{name}")
        if module is None:
            continue
        for value in list(vars(module).values()) + list(getattr(module, "_COMPILED", [])):
            if isinstance(value, Dispatcher) and value not in found:
                found.append(value)
    return found


def kernel_counts() -> tuple[int, int, int]:
    """(specializations in memory, loaded from the disk cache, compiled) over
    :func:`dispatchers`, since the process started."""
    ds = dispatchers()
    loaded = sum(sum(d.stats.cache_hits.values()) for d in ds)
    compiled = sum(sum(d.stats.cache_misses.values()) for d in ds)
    return sum(len(d.overloads) for d in ds), loaded, compiled
