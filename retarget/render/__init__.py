"""Offscreen previews of motions: frames, video and a contact sheet (pyrender, EGL/OSMesa).

    from retarget.render import configure_backend, render_preview
    configure_backend()            # the program picks PYOPENGL_PLATFORM (default egl)
    render_preview(sk, motion, Path("out/clip/preview"), every=10)

Importing this package imports no GL code (nor the scene code, until its names are
used) and sets no environment variable; see
docs/render.md for the backend, the camera and what the marks mean.
"""

__all__ = ["BACKENDS", "RenderUnavailable", "configure_backend", "release_renderer", "render_preview"]

_HOME = {"BACKENDS": "backend", "RenderUnavailable": "backend", "configure_backend": "backend",
         "release_renderer": "backend", "render_preview": "preview"}


def __getattr__(name: str):
    # loaded when first asked for: a run without previews never imports the scene code
    # (``retarget.render.files``, the names and sizes, is all the pipeline reads before)
    if name in _HOME:
        import importlib

        return getattr(importlib.import_module(f".{_HOME[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
