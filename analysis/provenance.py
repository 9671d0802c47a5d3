"""Which source files a policy's behaviour comes from, and their digest.

`edmas run` records the digest in ``runs.json`` (``policy_source_sha256``) and a resume into
the same folder refuses rows recorded under another one, so that no batch mixes rows of two
versions of a controller. The files hashed are those of the policy's class and its base
classes, and of the modules they reach through their globals (a helper imported by name, a
module imported whole, transitively) that belong to the same code: the same package, or,
for code imported from a folder that is not an installation directory (a checkout, a folder of
scripts), any module of that folder. Installed third-party packages (numpy, simpy) are not
hashed: their versions, not their files, are what a user changes.

A worker checks the code it runs against the submitting process's (:func:`edmas_source_digest`,
:func:`modules_digest` of :func:`policy_modules`): a long-lived Dask worker started before an
edit keeps the modules it imported then. Those digests name modules, not paths, so the same
code installed elsewhere (a checkout, site-packages, another machine) gives the same digest;
each file is hashed as the process first read it.
"""

from __future__ import annotations

import hashlib
import importlib
import inspect
import site
import sys
import sysconfig
from functools import cache
from pathlib import Path
from types import ModuleType
from typing import Any


def policy_source_digest(policy: Any) -> str | None:
    """sha256 of :func:`policy_source_files`; the plain digest of the file where that is one
    file (as recorded before more files were hashed); None where Python knows no source file
    for the policy's class itself."""
    files = policy_source_files(policy)
    if files is None:
        return None
    if len(files) == 1:
        return _sha256(files[0])
    digest = hashlib.sha256()
    for path in files:
        digest.update(bytes.fromhex(_sha256(path)))
    return digest.hexdigest()


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


EDMAS_PACKAGES = ("des", "models", "policies", "analysis")

_first_read: dict[Path, str] = {}


def _file_hash(path: Path) -> str:
    """sha256 of the file as this process first read it: what it imported (a worker hashes
    its code at its first replication, just after importing it), not what an edit made of it."""
    if path not in _first_read:
        _first_read[path] = _sha256(path)
    return _first_read[path]


def changed_since_read() -> list[Path]:
    """The files hashed by this process whose contents have changed since: it runs them as they
    were."""
    return [path for path, digest in _first_read.items() if not path.is_file() or _sha256(path) != digest]


@cache
def edmas_source_digest() -> str:
    """sha256 of edmas's own sources, every ``.py`` file of :data:`EDMAS_PACKAGES` by its path
    within them (:func:`_file_hash`)."""
    digest = hashlib.sha256()
    for package in EDMAS_PACKAGES:
        root = Path(importlib.import_module(package).__file__).resolve().parent
        for path in sorted(root.rglob("*.py")):
            digest.update(f"{package}/{path.relative_to(root).as_posix()}\0{_file_hash(path)}\0".encode())
    return digest.hexdigest()


def policy_modules(policy: Any) -> tuple[str, ...] | None:
    """The names of the modules whose files :func:`policy_source_files` hashes, sorted; None
    where it is None."""
    modules = _policy_modules(policy)
    return None if modules is None else tuple(sorted({_name(m) for m in modules if _module_file(m)}))


def modules_digest(names: tuple[str, ...]) -> str:
    """sha256 of the modules ``names`` (imported if need be) by name and :func:`_file_hash` of
    their files: the same for the same code wherever it is installed."""
    digest = hashlib.sha256()
    for name in names:
        path = _module_file(sys.modules.get(name) or importlib.import_module(name))
        digest.update(f"{name}\0{_file_hash(path) if path else '-'}\0".encode())
    return digest.hexdigest()


def policy_source_files(policy: Any) -> list[Path] | None:
    """The files of the policy's class and base classes, and of the modules of their code they
    reach (the module docstring says which), sorted; None where the class itself has no source
    file (typed in at the prompt, read from '<stdin>')."""
    modules = _policy_modules(policy)
    if modules is None:
        return None
    files = {path for cls in type(policy).__mro__[:-1] if (path := _class_file(cls)) is not None}
    files |= {path for m in modules if (path := _module_file(m)) is not None}  # a namespace package has none
    return sorted(files)


def _policy_modules(policy: Any) -> list[ModuleType] | None:
    """The modules of the policy's classes (those defined in their module's file) and the
    modules of their code these reach (:func:`_reached`); None where the policy's class has no
    source file."""
    anchors: list[ModuleType] = []
    for cls in type(policy).__mro__[:-1]:  # all but object
        path = _class_file(cls)
        if path is None and cls is type(policy):
            return None
        module = sys.modules.get(cls.__module__)
        if path is not None and module is not None and _module_file(module) == path and module not in anchors:
            anchors.append(module)
    return anchors + _reached(anchors)


def _reached(anchors: list[ModuleType]) -> list[ModuleType]:
    """The modules of the anchors' own code that their globals reach, transitively (through
    namespace packages too, which have no file of their own)."""
    owned = {(_import_root(m), _top(m)) for m in anchors if _import_root(m) is not None}
    seen: dict[str, ModuleType] = {_name(m): m for m in anchors}
    queue = list(anchors)
    while queue:
        for value in list(_namespace(queue.pop()).values()):
            module = value if _is_module(value) else _defining_module(value)
            if module is None or _name(module) in seen or not _is_owned(module, owned):
                continue
            seen[_name(module)] = module
            queue.append(module)
    return [m for m in seen.values() if m not in anchors]


def _namespace(module: ModuleType) -> dict[str, Any]:
    """The module's globals, read without attribute access: that would load a lazy module."""
    return object.__getattribute__(module, "__dict__")


def _name(module: ModuleType) -> str:
    name = _namespace(module).get("__name__")
    return name if isinstance(name, str) else ""


def _defining_module(value: Any) -> ModuleType | None:
    try:
        name = getattr(value, "__module__", None)
    except Exception:  # a proxy whose attribute access fails is no code of ours
        return None
    module = sys.modules.get(name) if isinstance(name, str) else None
    return module if _is_module(module) else None


def _is_module(value: Any) -> bool:
    """By its type: isinstance reads ``__class__``, which loads a lazy module."""
    return issubclass(type(value), ModuleType)


def _is_owned(module: ModuleType, owned: set[tuple[Path, str]]) -> bool:
    root = _import_root(module)
    if root is None:
        return False
    return any(root == anchor_root and (_top(module) == top or anchor_root not in _installation_dirs())
               for anchor_root, top in owned)


def _top(module: ModuleType) -> str:
    return _name(module).partition(".")[0]


def _import_root(module: ModuleType) -> Path | None:
    """The folder the module was imported from: its file's folder (a namespace package's own
    folder) less the package levels; None for a module of no folder (built-in, '<stdin>')."""
    levels = _name(module).count(".")
    path = _module_file(module)
    if path is not None:
        folder, levels = path.parent, levels + (path.name == "__init__.py")
    else:
        folders = [entry for entry in _namespace(module).get("__path__") or () if isinstance(entry, str)]
        if not folders or not _name(module):
            return None
        folder, levels = Path(folders[0]).resolve(), levels + 1  # the package's own folder
    return folder.parents[levels - 1] if 0 < levels <= len(folder.parents) else folder if levels == 0 else None


def _module_file(module: ModuleType) -> Path | None:
    name = _namespace(module).get("__file__")
    if not isinstance(name, str) or not name.endswith(".py"):
        return None
    path = Path(name).resolve()
    return path if path.is_file() else None


def _class_file(cls: type) -> Path | None:
    """The source file defining ``cls``, or None (a built-in or C class, a class typed in at
    the prompt, '<stdin>', a zip import)."""
    try:
        path = inspect.getsourcefile(cls)
    except (TypeError, OSError):
        return None
    return Path(path).resolve() if path is not None and Path(path).is_file() else None


@cache
def _installation_dirs() -> frozenset[Path]:
    """site-packages and the standard library's folders: code installed there is the
    installation's, hashed only within the policy's own package."""
    names = [*getattr(site, "getsitepackages", list)(), site.getusersitepackages(),
             *(sysconfig.get_paths()[key] for key in ("stdlib", "platstdlib", "purelib", "platlib"))]
    return frozenset(Path(name).resolve() for name in names)
