"""Headless MuJoCo rendering: choosing the OpenGL backend, and a fast offscreen camera renderer.

MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` once, when ``mujoco`` is first imported. Importing
``rrlfd.envs.adroit`` therefore calls :func:`configure_gl_backend` before anything imports mujoco: a value
the user set is kept; otherwise EGL is chosen when ``libEGL`` is installed, else OSMesa when ``libOSMesa``
is. If a renderer still cannot be built, :class:`RenderBackendError` says what to install or set.
State-only envs (``image_size=None``) never need a backend.

The Adroit models ship with a 3024x1680 offscreen buffer, 8x multisampling and a 4096² shadow map, which
make software rendering (Mesa llvmpipe) about 10x slower than needed. :class:`FastRenderer` turns these off
(``offsamples = 0``, offscreen buffer = image size, shadows off): reference/feasibility.md §3 measured
11 -> 135 RGB frames/s at 84 px, with images that still show the scene clearly. With shadows off it also
shrinks the unused shadow map (64 MB less memory per renderer; identical images) and builds its context with
the smallest font scale (no text is drawn), which cuts construction from about 0.7 s to 0.1 s.
"""

from __future__ import annotations

import atexit
import ctypes.util
import importlib
import os
import sys
import threading
import weakref
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from rrlfd.errors import ConfigError, RrlfdError

if TYPE_CHECKING:
    import mujoco

GL_ENV_VAR = "MUJOCO_GL"
"""The environment variable MuJoCo reads to choose its OpenGL backend."""

# Headless backends in order of preference, with the shared library each one needs.
_HEADLESS_BACKENDS: tuple[tuple[str, str], ...] = (("egl", "EGL"), ("osmesa", "OSMesa"))
_SHADOW_MAP_SIZE = 1  # shadows are off; the model's 4096² map would only take memory
_INSTALL_HINT = (
    "install EGL (`apt-get install libegl1`) or OSMesa (`apt-get install libosmesa6` and set "
    "MUJOCO_GL=osmesa), or set MUJOCO_GL to a backend that works on this machine before Python starts"
)


class RenderBackendError(RrlfdError, RuntimeError):
    """No OpenGL backend can render MuJoCo scenes here (a system library is missing or MUJOCO_GL is wrong)."""


def select_gl_backend(
    environ: Mapping[str, str], find_library: Callable[[str], str | None] = ctypes.util.find_library
) -> str | None:
    """Choose the value of ``MUJOCO_GL``.

    Args:
        environ: the process environment (a value set there wins).
        find_library: locates a shared library by its short name (``"EGL"``); ``ctypes.util.find_library``.

    Returns:
        The user's value if set, else the first headless backend whose library is installed, else ``None``.
    """
    user_value = environ.get(GL_ENV_VAR)
    if user_value:
        return user_value
    for backend, library in _HEADLESS_BACKENDS:
        if find_library(library) is not None:
            return backend
    return None


def configure_gl_backend() -> str | None:
    """Set ``MUJOCO_GL`` for this process (unless the user did, or mujoco is already imported).

    Returns:
        The backend in use, or ``None`` if none was set (no headless backend found, or mujoco was imported
        before this module without ``MUJOCO_GL``, which leaves it on GLFW, a backend that needs a display).
    """
    if os.environ.get(GL_ENV_VAR):
        return os.environ[GL_ENV_VAR]
    if "mujoco" in sys.modules:
        return None
    backend = select_gl_backend(os.environ)
    if backend is not None:
        os.environ[GL_ENV_VAR] = backend
    return backend


_MUJOCO_IMPORTED_FIRST = "mujoco" in sys.modules and not os.environ.get(GL_ENV_VAR)
GL_BACKEND = configure_gl_backend()
"""The OpenGL backend chosen when this module was imported (``None``: MuJoCo's default, GLFW)."""


def backend_error_message(backend: str | None, detail: str, mujoco_imported_first: bool = False) -> str:
    """The one-sentence message of :class:`RenderBackendError`.

    Args:
        backend: the ``MUJOCO_GL`` value in use (``None`` if unset).
        detail: the underlying error.
        mujoco_imported_first: mujoco was imported before ``rrlfd.envs.adroit`` without ``MUJOCO_GL``.

    Returns:
        The message.
    """
    if backend is not None:
        return f"MuJoCo cannot render with MUJOCO_GL={backend!r} ({detail}); {_INSTALL_HINT}."
    if mujoco_imported_first:
        return (
            f"MuJoCo cannot render ({detail}): mujoco was imported before rrlfd.envs.adroit without "
            "MUJOCO_GL, so it uses GLFW, which needs a display; set MUJOCO_GL=egl (or osmesa) before Python "
            "starts."
        )
    return (
        f"MuJoCo cannot render ({detail}) and no headless OpenGL backend (libEGL or libOSMesa) is installed; "
        f"{_INSTALL_HINT}."
    )


def _import_mujoco() -> None:
    """Import mujoco now, so that an OpenGL backend that breaks its import fails with a clear message.

    (With ``MUJOCO_GL=osmesa`` but no libOSMesa, ``import mujoco`` itself raises PyOpenGL's AttributeError.)
    """
    try:
        import mujoco  # noqa: F401
    except ModuleNotFoundError as err:
        if err.name == "mujoco":
            raise
        raise RenderBackendError(backend_error_message(GL_BACKEND, _describe(err))) from err
    except (AttributeError, ImportError, OSError, RuntimeError) as err:
        raise RenderBackendError(backend_error_message(GL_BACKEND, _describe(err))) from err
    missing = _missing_backend_entry_point(GL_BACKEND)
    if missing is not None:
        raise RenderBackendError(backend_error_message(GL_BACKEND, missing))


# The first function each headless backend's context needs, by MUJOCO_GL value: (PyOpenGL module, name).
_BACKEND_ENTRY_POINTS = {
    "egl": ("OpenGL.EGL", "eglGetDisplay"),
    "osmesa": ("OpenGL.osmesa", "OSMesaCreateContextExt"),
}


def _missing_backend_entry_point(backend: str | None) -> str | None:
    """Why ``backend`` cannot create a context, or ``None`` if its library is there.

    PyOpenGL 4 imports fine without the backend's library and binds its functions to null pointers
    (PyOpenGL 3 raised at ``import mujoco``), so ask for the first function a context needs, before a
    renderer fails on it.
    """
    if backend not in _BACKEND_ENTRY_POINTS:
        return None
    module_name, function = _BACKEND_ENTRY_POINTS[backend]
    try:
        available = bool(getattr(importlib.import_module(module_name), function))
    except (AttributeError, ImportError, OSError, RuntimeError) as err:
        return _describe(err)
    return None if available else f"PyOpenGL finds no library that provides {function}"


def _describe(err: BaseException) -> str:
    return f"{type(err).__name__}: {err}".splitlines()[0]


_import_mujoco()


class FastRenderer:
    """Render one camera of a MuJoCo model offscreen as uint8 RGB [S, S, 3], with the fast settings.

    Creating it sets ``model.vis.quality.offsamples = 0``, shrinks ``shadowsize`` and sets the offscreen
    buffer to the image size (all read only when a rendering context is created, so other renderers of the
    same model keep theirs). All renderers of a thread share one OpenGL context: Mesa spends about a second
    on the first MuJoCo context of each OpenGL context and about 0.1 s on later ones, so a second env in a
    process starts 10x faster.

    Args:
        model: the MuJoCo model.
        size: image height and width S in pixels.
        camera: the name of a camera of the model.

    Raises:
        ConfigError: ``camera`` is not a camera of the model, or ``size`` is not positive.
        RenderBackendError: no OpenGL backend works here.
    """

    def __init__(self, model: mujoco.MjModel, size: int, camera: str) -> None:
        import mujoco

        cameras = [model.camera(i).name for i in range(model.ncam)]
        if camera not in cameras:
            raise ConfigError(f"unknown camera {camera!r}; this model has: {', '.join(cameras)}.")
        if size < 1:
            raise ConfigError(f"image size must be a positive number of pixels; got {size}.")
        self.size = size
        self.camera = camera
        self._model = model
        model.vis.quality.offsamples = 0
        model.vis.global_.offwidth = size
        model.vis.global_.offheight = size
        model.vis.quality.shadowsize = _SHADOW_MAP_SIZE
        try:
            self._gl_context = _shared_gl_context(size)
            self._gl_context.make_current()
            self._context: mujoco.MjrContext | None = mujoco.MjrContext(
                model, mujoco.mjtFontScale.mjFONTSCALE_50.value
            )
        except (ImportError, OSError, RuntimeError, AttributeError, mujoco.FatalError) as err:
            backend = os.environ.get(GL_ENV_VAR) or None
            message = backend_error_message(backend, _describe(err), _MUJOCO_IMPORTED_FIRST)
            raise RenderBackendError(message) from err
        self._scene = mujoco.MjvScene(model, maxgeom=_MAX_GEOMS)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        self._option = mujoco.MjvOption()
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = cameras.index(camera)
        self._rect = mujoco.MjrRect(0, 0, size, size)
        self._buffer = np.empty((size, size, 3), dtype=np.uint8)
        _LIVE_RENDERERS.add(self)

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """Render the camera at the state held by ``data`` (its derived quantities must be current).

        Args:
            data: the simulation data.

        Returns:
            uint8 [S, S, 3] RGB image (a new array, top row first).
        """
        import mujoco

        if self._context is None:
            raise RuntimeError("the renderer is closed.")
        self._gl_context.make_current()
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)  # the context is shared
        mujoco.mjv_updateScene(
            self._model, data, self._option, None, self._camera, mujoco.mjtCatBit.mjCAT_ALL, self._scene
        )
        mujoco.mjr_render(self._rect, self._scene, self._context)
        mujoco.mjr_readPixels(self._buffer, None, self._rect, self._context)
        return np.flipud(self._buffer).copy()  # OpenGL reads bottom-up

    def close(self) -> None:
        """Release the renderer's OpenGL resources (safe to call twice)."""
        if self._context is not None:
            self._gl_context.make_current()
            self._context.free()
            self._context = None
        _LIVE_RENDERERS.discard(self)


_MAX_GEOMS = 10_000  # mujoco.Renderer's default scene capacity
_GL_CONTEXTS: dict[tuple[int, int], Any] = {}  # (process id, thread id) -> shared OpenGL context
_LIVE_RENDERERS: weakref.WeakSet[FastRenderer] = weakref.WeakSet()


def _shared_gl_context(size: int) -> Any:
    """The OpenGL context of this thread (created on first use; a forked child makes its own)."""
    import mujoco

    key = (os.getpid(), threading.get_ident())
    if key not in _GL_CONTEXTS:
        _GL_CONTEXTS[key] = mujoco.GLContext(size, size)
        # After mujoco.egl registers its display teardown, so this exit hook runs before that one.
        atexit.unregister(_release_gl_contexts)
        atexit.register(_release_gl_contexts)
    return _GL_CONTEXTS[key]


def _release_gl_contexts() -> None:
    """Free the renderers, then the contexts, before interpreter teardown (OSMesa complains otherwise)."""
    for renderer in list(_LIVE_RENDERERS):
        renderer.close()
    for key in [k for k in _GL_CONTEXTS if k[0] == os.getpid()]:
        _GL_CONTEXTS.pop(key).free()
