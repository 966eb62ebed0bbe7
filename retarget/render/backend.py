"""Choosing the OpenGL backend and holding the one offscreen renderer of a process.

PyOpenGL reads ``PYOPENGL_PLATFORM`` once, when it is first imported, so the program
must choose before anything imports pyrender: the CLI entry, a worker's start-up or an
explicit :func:`configure_backend` call. Importing this module sets nothing and imports
no GL code. When nothing has chosen by the time the first frame is drawn,
:func:`pyrender_module` calls :func:`configure_backend` itself (EGL) at that point of
use, never at import time.
"""

from __future__ import annotations

import os
import sys

import numpy as np

from ..errors import RetargetError

BACKENDS = ("egl", "osmesa")
DEFAULT_BACKEND = "egl"
APT_PACKAGES = {
    "egl": "libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 libxrender1",
    "osmesa": "libosmesa6 libgl1-mesa-dri libxrender1",
}


class RenderUnavailable(RetargetError):
    """Offscreen OpenGL could not be set up; says which system packages to install.

    backend : the PYOPENGL_PLATFORM in use; cause : the underlying error text
    """

    def __init__(self, message: str, backend: str | None = None, cause: str | None = None):
        self.backend = backend
        self.cause = cause
        super().__init__(message)


def _install_hint(backend: str | None) -> str:
    pkgs = APT_PACKAGES.get(backend or DEFAULT_BACKEND, APT_PACKAGES[DEFAULT_BACKEND])
    return f"install the system packages: apt-get install -y {pkgs}"


def _loaded_platform() -> str | None:
    """The backend PyOpenGL already committed to in this process, or None if not loaded."""
    mod = sys.modules.get("OpenGL.platform")
    platform = getattr(mod, "PLATFORM", None) if mod is not None else None
    if platform is None:
        return None
    name = type(platform).__name__.lower()
    for b in BACKENDS + ("glx", "wgl", "darwin"):
        if name.startswith(b):
            return b
    return name


def configure_backend(platform: str | None = None) -> str:
    """Choose the GL backend for this process; call before pyrender is imported.

    platform : "egl" or "osmesa"; None keeps a ``PYOPENGL_PLATFORM`` the user already set,
        else picks "egl" (Mesa llvmpipe works without a GPU or display).
    Returns the backend in effect. Raises RenderUnavailable for an unknown backend, or
    when PyOpenGL was already imported with a different one (too late to switch).
    """
    chosen = platform or os.environ.get("PYOPENGL_PLATFORM") or DEFAULT_BACKEND
    chosen = chosen.lower()
    if chosen not in BACKENDS:
        raise RenderUnavailable(
            f"PYOPENGL_PLATFORM={chosen!r} cannot render offscreen; choices: {', '.join(BACKENDS)}",
            backend=chosen,
        )
    loaded = _loaded_platform()
    if loaded is not None and loaded != chosen:
        raise RenderUnavailable(
            f"PyOpenGL was already imported with the {loaded!r} backend, so {chosen!r} cannot be "
            "used; call retarget.render.configure_backend() before anything imports pyrender or OpenGL",
            backend=chosen,
        )
    os.environ["PYOPENGL_PLATFORM"] = chosen
    return chosen


def pyrender_module():
    """Import pyrender (choosing the backend first if the program has not)."""
    if "pyrender" in sys.modules and "PYOPENGL_PLATFORM" in os.environ:
        return sys.modules["pyrender"]
    backend = configure_backend()
    # pyrender 0.1.45 uses np.infty, which numpy 2 removed.
    if not hasattr(np, "infty"):
        np.infty = np.inf
    try:
        import pyrender
    except Exception as e:  # ImportError, or OpenGL failing to load its libraries
        raise RenderUnavailable(
            f"cannot load pyrender/OpenGL with the {backend!r} backend ({e}); {_install_hint(backend)}",
            backend=backend, cause=str(e),
        ) from e
    return pyrender


_RENDERER: tuple | None = None  # (pid, OffscreenRenderer)


def offscreen_renderer(width: int, height: int):
    """The process's one ``pyrender.OffscreenRenderer``, resized to ``width x height``.

    Created on first use and reused by every later call in the same process. A process
    forked from one that already had a context starts its own (use the ``spawn`` start
    method for workers: a GL context does not survive a fork).
    """
    global _RENDERER
    pyrender = pyrender_module()
    if _RENDERER is None or _RENDERER[0] != os.getpid():
        backend = os.environ.get("PYOPENGL_PLATFORM")
        try:
            renderer = pyrender.OffscreenRenderer(int(width), int(height))
        except Exception as e:  # EGL/OSMesa failures surface as many exception types
            raise RenderUnavailable(
                f"offscreen OpenGL ({backend}) is unavailable: {type(e).__name__}: {e}; {_install_hint(backend)}",
                backend=backend, cause=str(e),
            ) from e
        _RENDERER = (os.getpid(), renderer)
    renderer = _RENDERER[1]
    renderer.viewport_width, renderer.viewport_height = int(width), int(height)
    return renderer


def release_renderer() -> None:
    """Free this process's renderer (e.g. before a worker exits); the next use makes a new one."""
    global _RENDERER
    if _RENDERER is not None and _RENDERER[0] == os.getpid():
        _RENDERER[1].delete()
    _RENDERER = None
