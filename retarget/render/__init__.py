"""Offscreen previews of motions: frames, video and a contact sheet (pyrender, EGL/OSMesa).

    from retarget.render import configure_backend, render_preview
    configure_backend()            # the program picks PYOPENGL_PLATFORM (default egl)
    render_preview(sk, motion, Path("out/clip/preview"), every=10)

Importing this package imports no GL code and sets no environment variable; see
docs/render.md for the backend, the camera and what the marks mean.
"""

from .backend import BACKENDS, RenderUnavailable, configure_backend, release_renderer
from .preview import render_preview

__all__ = ["BACKENDS", "RenderUnavailable", "configure_backend", "release_renderer", "render_preview"]
