"""Can Qt load a platform plugin here? Checked before the QApplication exists.

Without the plugin's system libraries Qt prints a page of advice and aborts the process
(SIGABRT) when the QApplication is created: on a fresh Debian desktop, PySide6's xcb
plugin misses ``libxcb-cursor.so.0``, ``libxcb-icccm.so.4`` and ``libxcb-keysyms.so.1``.
``check_platform()`` asks ``ldd`` which libraries of the requested plugin do not resolve
and raises one ``UserError`` naming them and the command that installs them.

This module imports no Qt (it must run before Qt is loaded) and is also a small command
that ``scripts/sysdeps.sh`` uses, so the list of packages is derived from ``ldd`` in one
place::

    python -m app.ui.qt_platform --missing-packages xcb offscreen wayland
"""

from __future__ import annotations

import ctypes
import importlib.util
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

from agsa.errors import UserError

_SPECIAL_PACKAGES = {
    "libglib-2.0.so.0": "libglib2.0-0",
    "libgthread-2.0.so.0": "libglib2.0-0",
    "libgobject-2.0.so.0": "libglib2.0-0",
    "libgio-2.0.so.0": "libglib2.0-0",
}
"""Sonames whose Debian package does not follow the usual naming rule (see ``debian_package``)."""


def qt_root() -> Path | None:
    """PySide6's bundled Qt folder (``.../PySide6/Qt``), found without importing Qt."""
    spec = importlib.util.find_spec("PySide6")
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(next(iter(spec.submodule_search_locations))) / "Qt"


def plugin_path(platform: str) -> Path | None:
    root = qt_root()
    if root is None:
        return None
    path = root / "plugins" / "platforms" / f"libq{platform}.so"
    return path if path.is_file() else None


def requested_platforms(env: dict[str, str] | None = None) -> list[str]:
    """The platform plugins Qt will try, in order (``QT_QPA_PLATFORM``, else Qt's Linux default)."""
    env = dict(os.environ if env is None else env)
    given = env.get("QT_QPA_PLATFORM", "").strip()
    if given:
        return [p.split(":", 1)[0] for p in given.split(";") if p.strip()]
    if env.get("XDG_SESSION_TYPE") == "wayland" and env.get("WAYLAND_DISPLAY"):
        return ["wayland", "xcb"]
    return ["xcb"]


def missing_libraries(platform: str) -> list[str]:
    """Sonames the plugin needs that the dynamic loader cannot find (empty when it loads)."""
    path = plugin_path(platform)
    if path is None:
        return []
    if shutil.which("ldd"):
        out = subprocess.run(["ldd", str(path)], capture_output=True, text=True, timeout=30).stdout
        return sorted({m.group(1) for m in re.finditer(r"^\s*(\S+)\s+=>\s+not found", out, re.M)})
    try:  # no ldd: the loader names only the first missing library
        ctypes.CDLL(str(path), mode=os.RTLD_LAZY)
    except OSError as exc:
        m = re.match(r"(\S+\.so[.\d]*): cannot open shared object file", str(exc))
        return [m.group(1)] if m else [str(exc)]
    return []


def debian_package(soname: str) -> str:
    """Debian's package for a library soname: libxcb-icccm.so.4 -> libxcb-icccm4 (Debian policy 8.1)."""
    if soname in _SPECIAL_PACKAGES:
        return _SPECIAL_PACKAGES[soname]
    m = re.fullmatch(r"(.+?)\.so\.(\d+)(?:\.\d+)*", soname)
    if not m:
        return soname
    name, version = m.group(1).lower(), m.group(2)
    return f"{name}-{version}" if name[-1].isdigit() else f"{name}{version}"


def install_command(packages: list[str]) -> str:
    sudo = "" if hasattr(os, "geteuid") and os.geteuid() == 0 else "sudo "
    return f"{sudo}apt-get install -y {' '.join(packages)}"


def check_platform(env: dict[str, str] | None = None) -> None:
    """Raise one readable ``UserError`` if none of the requested platform plugins can load."""
    env = dict(os.environ if env is None else env)
    problems: list[str] = []
    for platform in requested_platforms(env):
        missing = missing_libraries(platform)
        if missing:
            pkgs = sorted({debian_package(s) for s in missing})
            problems.append(f"Qt's {platform} platform plugin cannot load: missing {', '.join(missing)}; "
                            f"install them with: {install_command(pkgs)} (or: make sysdeps)")
        elif platform == "xcb" and not env.get("DISPLAY"):
            problems.append("no X display (DISPLAY is not set)")
        elif platform == "wayland" and not env.get("WAYLAND_DISPLAY"):
            problems.append("no Wayland display (WAYLAND_DISPLAY is not set)")
        else:
            return
    raise UserError("; ".join(problems) + "; or run without a screen: python main.py --offscreen app")


def main(argv: list[str]) -> int:
    if not argv or argv[0] != "--missing-packages":
        print("usage: python -m app.ui.qt_platform --missing-packages PLATFORM...", file=sys.stderr)
        return 2
    pkgs = sorted({debian_package(s) for p in (argv[1:] or ["xcb"]) for s in missing_libraries(p)})
    print(" ".join(pkgs))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
