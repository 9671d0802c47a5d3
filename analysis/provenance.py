"""Which source files a policy's behaviour comes from, and their digest.

`edmas run` records the digest in ``runs.json`` (``policy_source_sha256``) and a resume into
the same folder refuses rows recorded under another one, so that no batch mixes rows of two
versions of a controller. The files hashed are those of the policy's class and its base
classes, and of the modules they reach through their globals (a helper imported by name, a
module imported whole, transitively) that belong to the same code: the same package, or,
for code imported from a folder that is not an installation directory (a checkout, a folder of
scripts), any module of that folder. Installed third-party packages (numpy, simpy) are not
hashed: their versions, not their files, are what a user changes.
"""

from __future__ import annotations

import hashlib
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
        return hashlib.sha256(files[0].read_bytes()).hexdigest()
    digest = hashlib.sha256()
    for path in files:
        digest.update(hashlib.sha256(path.read_bytes()).digest())
    return digest.hexdigest()


def policy_source_files(policy: Any) -> list[Path] | None:
    """The files of the policy's class and base classes, and of the modules of their code they
    reach (the module docstring says which), sorted; None where the class itself has no source
    file (typed in at the prompt, read from '<stdin>')."""
    anchors: list[ModuleType] = []
    files: set[Path] = set()
    for cls in type(policy).__mro__[:-1]:  # all but object
        path = _class_file(cls)
        if path is None and cls is type(policy):
            return None
        if path is None:
            continue
        files.add(path)
        module = sys.modules.get(cls.__module__)
        if module is not None and _module_file(module) == path and module not in anchors:
            anchors.append(module)
    for module in _reached(anchors):
        files.add(_module_file(module))
    return sorted(files)


def _reached(anchors: list[ModuleType]) -> list[ModuleType]:
    """The modules of the anchors' own code that their globals reach, transitively."""
    owned = {(_import_root(m), _top(m)) for m in anchors if _import_root(m) is not None}
    seen: dict[str, ModuleType] = {m.__name__: m for m in anchors}
    queue = list(anchors)
    while queue:
        for value in list(vars(queue.pop()).values()):
            module = value if isinstance(value, ModuleType) else _defining_module(value)
            if module is None or module.__name__ in seen or not _is_owned(module, owned):
                continue
            seen[module.__name__] = module
            queue.append(module)
    return [m for name, m in seen.items() if m not in anchors]


def _defining_module(value: Any) -> ModuleType | None:
    try:
        name = getattr(value, "__module__", None)
    except Exception:  # a proxy whose attribute access fails is no code of ours
        return None
    return sys.modules.get(name) if isinstance(name, str) else None


def _is_owned(module: ModuleType, owned: set[tuple[Path, str]]) -> bool:
    root = _import_root(module)
    if root is None or _module_file(module) is None:
        return False
    return any(root == anchor_root and (_top(module) == top or anchor_root not in _installation_dirs())
               for anchor_root, top in owned)


def _top(module: ModuleType) -> str:
    return module.__name__.partition(".")[0]


def _import_root(module: ModuleType) -> Path | None:
    """The folder the module was imported from: its file's folder less the package levels."""
    path = _module_file(module)
    if path is None:
        return None
    levels = module.__name__.count(".") + (path.name == "__init__.py")
    return path.parents[levels] if levels < len(path.parents) else None


def _module_file(module: ModuleType) -> Path | None:
    name = getattr(module, "__file__", None)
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
